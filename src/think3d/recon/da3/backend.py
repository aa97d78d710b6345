"""The Depth Anything 3 reconstruction backend: official preprocessing, our network, points
from depth and cameras, camera 1 as the world origin."""

from __future__ import annotations

import os
from collections.abc import Sequence
from contextlib import AbstractContextManager
from pathlib import Path
from typing import Any

import numpy as np
import torch

from think3d.errors import ReconstructionError
from think3d.recon.base import ReconstructionSettings
from think3d.recon.checkpoints import weights_fingerprint
from think3d.recon.da3.network import DA3Network
from think3d.recon.da3.preprocess import DA3_PROCESS_RES, Placement, da3_resize, normalise
from think3d.recon.da3.weights import Preset, load_da3, resolve_weights
from think3d.recon.postprocess import reanchor, select_points
from think3d.recon.torch_backend import TorchReconstructor, resolve_device
from think3d.scene import Camera, Scene

__all__ = ["DA3_CONF_PERCENTILE", "DA3Reconstructor", "da3_points"]

DA3_CONF_PERCENTILE = 40.0
"""Pixels at or below this percentile of ``depth_conf`` are dropped (the official GLB export)."""


class DA3Reconstructor(TorchReconstructor):
    """Reconstruct with Depth Anything 3 (SMALL or BASE, Apache-2.0 weights).

    Args:
        weights: checkpoint file or folder; ``None`` uses ``$THINK3D_DA3_WEIGHTS`` or the hub.
        preset: ``"small"`` or ``"base"`` (which hub repo to fetch; a given file says itself).
        device: ``"auto"``, ``"cpu"``, ``"cuda"``, ...
        process_res: the longer side of the network's input (official default 504).
        conf_percentile: the confidence filter (see :data:`DA3_CONF_PERCENTILE`).
        dtype: ``torch.float32`` (default, also for ``None``; the official network's function) or
            ``torch.bfloat16`` (autocast: 0.3-0.6x the fp32 time on a CPU with bf16 support,
            at a few 1e-3 relative difference in depth with random weights; ``bench/da3.py
            --bf16`` measures it on your machine).
        network: an already built network (tests); ``weights_id`` then names it.
    """

    name = "da3"

    def __init__(
        self,
        weights: str | os.PathLike[str] | None = None,
        preset: Preset = "small",
        device: str = "auto",
        process_res: int = DA3_PROCESS_RES,
        conf_percentile: float = DA3_CONF_PERCENTILE,
        dtype: torch.dtype | None = None,
        network: DA3Network | torch.nn.Module | None = None,
        weights_id: str | None = None,
        threads: int | None = None,
    ) -> None:
        self.process_res = process_res
        self.conf_percentile = conf_percentile
        self.dtype = dtype or torch.float32  # None: fp32, the official network's function
        if network is not None:
            path, named = None, weights_id or "in-memory network"
        else:
            path = resolve_weights(weights, preset)
            named = weights_id or f"da3:{weights_fingerprint(path)}"
        super().__init__(resolve_device(device), network, path, named, threads)

    @property
    def weights_id(self) -> str:
        # The preprocessing, filter and precision are part of what made a scene: in the key.
        precision = "" if self.dtype == torch.float32 else f":{str(self.dtype).split('.')[-1]}"
        return f"{self._weights_id}:res{self.process_res}:p{self.conf_percentile:g}{precision}"

    def load(self, weights_path: Path) -> torch.nn.Module:
        return load_da3(weights_path, device=self.device)

    def prepare(
        self, images: Sequence[np.ndarray]
    ) -> tuple[torch.Tensor, tuple[np.ndarray, list[Placement]]]:
        resized, placements = da3_resize(images, self.process_res)
        return torch.from_numpy(normalise(resized))[None].to(self.device), (resized, placements)

    def precision(self) -> AbstractContextManager[Any]:
        return torch.autocast(
            self.device.type, dtype=self.dtype, enabled=self.dtype != torch.float32
        )

    def to_scene(
        self,
        output: Any,
        prepared: Any,
        images: Sequence[np.ndarray],
        settings: ReconstructionSettings,
    ) -> Scene:
        resized, placements = prepared
        return da3_points(
            depth=output["depth"][0].float().cpu().numpy(),
            depth_conf=output["depth_conf"][0].float().cpu().numpy(),
            extrinsics=output["extrinsics"][0].float().cpu().numpy(),
            intrinsics=output["intrinsics"][0].float().cpu().numpy(),
            images=resized,
            placements=placements,
            original_sizes=[(image.shape[1], image.shape[0]) for image in images],
            settings=settings,
            conf_percentile=self.conf_percentile,
            # What only this backend knows; recon.api adds backend, weights, settings, images.
            source={"network_size": [int(resized.shape[2]), int(resized.shape[1])]},
        )


def da3_points(
    *,
    depth: np.ndarray,
    depth_conf: np.ndarray,
    extrinsics: np.ndarray,
    intrinsics: np.ndarray,
    images: np.ndarray,
    placements: Sequence[Placement],
    original_sizes: Sequence[tuple[int, int]],
    settings: ReconstructionSettings,
    conf_percentile: float = DA3_CONF_PERCENTILE,
    source: dict | None = None,
) -> Scene:
    """DA3's outputs as a Scene in our frame (camera 1 at the origin, OpenCV axes).

    Pixel ``(u, v)`` of view i lands at ``R_iᵀ (depth · K_i⁻¹ [u, v, 1] − t_i)`` with
    ``[R_i | t_i]`` its world-to-camera extrinsics (the official exporter's rule); pixels at or
    below the ``conf_percentile`` of ``depth_conf`` (over all views), on depth edges, or with a
    non-positive depth are dropped; the world is then moved so that camera 1 is the origin, and
    each camera's K is stated for its own input image.

    Args:
        depth, depth_conf: ``(N, H, W)``.
        extrinsics: ``(N, 3, 4)`` world-to-camera; intrinsics: ``(N, 3, 3)`` at H x W.
        images: ``(N, H, W, 3)`` uint8, the network's input (colors).
    """
    views, height, width = depth.shape
    rows, cols = np.mgrid[0:height, 0:width]
    pixels = np.stack([cols, rows, np.ones_like(cols)], axis=-1).reshape(-1, 3).astype(np.float64)
    c2w = np.zeros((views, 4, 4))
    world = np.empty((views, height * width, 3))
    for k in range(views):
        rotation, translation = extrinsics[k, :, :3].astype(np.float64), extrinsics[k, :, 3]
        local = depth[k].reshape(-1, 1) * (pixels @ np.linalg.inv(intrinsics[k]).T)
        world[k] = (local - translation) @ rotation  # Rᵀ (x − t), row-wise
        c2w[k, :3, :3], c2w[k, :3, 3], c2w[k, 3, 3] = rotation.T, -rotation.T @ translation, 1.0
    threshold = float(np.percentile(depth_conf, conf_percentile))
    indices = select_points(
        (depth_conf > threshold).astype(np.float32),
        depth,
        threshold=0.5,
        edge_rtol=settings.edge_rtol,
        max_points=settings.max_points,
    )
    if len(indices) == 0:
        raise ReconstructionError(
            "no DA3 pixel passed the confidence and depth filters; check the input images"
        )
    poses, points = reanchor(c2w, world.reshape(-1, 3)[indices])
    cameras = tuple(
        Camera.from_c2w(
            placements[k].intrinsics_for_input(intrinsics[k]), poses[k], *original_sizes[k]
        )
        for k in range(views)
    )
    confidence = depth_conf.reshape(-1)[indices]
    return Scene(
        points=points.astype(np.float32),
        colors=images.reshape(-1, 3)[indices],
        cameras=cameras,
        conf=(1.0 - 1.0 / confidence).astype(np.float16),  # ≥ 1 → a [0, 1) score
        source=source or {},
    )
