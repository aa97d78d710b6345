"""The Pi3 reconstruction backend: official preprocessing, the network, our post-processing."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from think3d.recon.base import ReconstructionSettings
from think3d.recon.pi3.network import Pi3, Pi3Output
from think3d.recon.pi3.weights import load_pi3, resolve_weights, weights_fingerprint
from think3d.recon.postprocess import points_to_scene
from think3d.recon.preprocess import pi3_resize
from think3d.recon.torch_backend import TorchReconstructor, resolve_device
from think3d.scene import Scene

__all__ = ["Pi3Reconstructor", "resolve_device"]


class Pi3Reconstructor(TorchReconstructor):
    """Reconstruct with Pi3. The network is loaded on first use and kept.

    Args:
        weights: checkpoint path; ``None`` uses ``$THINK3D_PI3_WEIGHTS`` or the hub cache.
        device: ``"auto"``, ``"cpu"``, ``"cuda"``, ``"cuda:1"``, ...
        dtype: trunk dtype; default bf16 on CUDA (with fp32 heads) and fp32 on the CPU.
        network: an already built network (tests, notebooks); ``weights_id`` then names it.
        threads: PyTorch CPU threads for the forward pass (``None``: leave PyTorch's setting).
    """

    name = "pi3"

    def __init__(
        self,
        weights: str | os.PathLike[str] | None = None,
        device: str = "auto",
        dtype: torch.dtype | None = None,
        network: Pi3 | None = None,
        weights_id: str | None = None,
        threads: int | None = None,
    ) -> None:
        resolved = resolve_device(device)
        self.dtype = dtype or (torch.bfloat16 if resolved.type == "cuda" else torch.float32)
        if network is not None:
            path, named = None, weights_id or "in-memory network"
        else:
            path = resolve_weights(weights)
            named = weights_id or weights_fingerprint(path)
        super().__init__(resolved, network, path, named, threads)

    def network(self) -> Pi3:
        network: Pi3 = super().network()
        return network

    def load(self, weights_path: Path) -> Pi3:
        return load_pi3(weights_path, device=self.device, dtype=self.dtype)

    def prepare(self, images: Sequence[np.ndarray]) -> tuple[torch.Tensor, np.ndarray]:
        resized = pi3_resize(images)
        batch = torch.from_numpy(resized).permute(0, 3, 1, 2)[None].float().div(255.0)
        return batch.to(self.device), resized

    def to_scene(
        self,
        output: Pi3Output,
        prepared: Any,
        images: Sequence[np.ndarray],
        settings: ReconstructionSettings,
    ) -> Scene:
        resized = prepared
        return points_to_scene(
            points_world=output.points[0].cpu().numpy(),
            local_points=output.local_points[0].cpu().numpy(),
            c2w=output.camera_poses[0].cpu().numpy(),
            images=resized,
            confidence=torch.sigmoid(output.conf[0, ..., 0]).cpu().numpy(),
            original_sizes=[(image.shape[1], image.shape[0]) for image in images],
            threshold=settings.conf_threshold,
            edge_rtol=settings.edge_rtol,
            max_points=settings.max_points,
            # What only this backend knows; recon.api adds backend, weights, settings, images.
            source={"network_size": [int(resized.shape[2]), int(resized.shape[1])]},
        )
