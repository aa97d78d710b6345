"""What the two network backends (Pi3 and DA3) share: a device, a checkpoint found when the
backend is made and loaded on its first reconstruction (or a network given), PyTorch's CPU
threads for the forward pass, and the stages a reconstruction reports. Each backend says only
how it loads, prepares its input and turns its output into a scene.
"""

from __future__ import annotations

from collections.abc import Sequence
from contextlib import AbstractContextManager, nullcontext
from pathlib import Path
from typing import Any

import numpy as np
import torch

from think3d.errors import InvalidInputError
from think3d.limits import echo
from think3d.recon.base import Progress, ReconstructionSettings
from think3d.scene import Scene

__all__ = ["TorchReconstructor", "resolve_device"]


def resolve_device(device: str) -> torch.device:
    """``"auto"`` is CUDA when available, else the CPU; anything else must name a device this
    PyTorch can use (a typo or CUDA on a CPU-only build is an input error, said now)."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        resolved = torch.device(device)
    except (RuntimeError, TypeError, ValueError):
        raise InvalidInputError(
            f"device: {echo(device)} is not a device; use auto, cpu, cuda or cuda:N"
        ) from None
    if resolved.type == "cuda":
        if not torch.cuda.is_available():
            raise InvalidInputError(
                f"device: {device}: this PyTorch has no usable CUDA (a CPU-only build, or no "
                "GPU); use --device cpu or auto"
            )
        if resolved.index is not None and resolved.index >= torch.cuda.device_count():
            raise InvalidInputError(
                f"device: {device}: there are {torch.cuda.device_count()} CUDA devices"
            )
    elif resolved.type not in ("cpu", "mps"):
        raise InvalidInputError(f"device: {device}: use auto, cpu, cuda or cuda:N")
    return resolved


class TorchReconstructor:
    """A network backend's skeleton: :meth:`reconstruct` reports ``load`` (the network, loaded
    once), ``preprocess`` (:meth:`prepare`), ``forward`` (the network under inference mode, with
    :meth:`precision`) and ``filter`` (:meth:`to_scene`).

    Args:
        device: a resolved device (:func:`resolve_device`).
        network: an already built network (tests, notebooks), or ``None`` to load
            ``weights_path`` on first use (:meth:`load`).
        weights_id: what names the weights in cache keys.
        threads: PyTorch CPU threads for the forward pass (``None``: leave PyTorch's setting).
    """

    name: str

    def __init__(
        self,
        device: torch.device,
        network: torch.nn.Module | None,
        weights_path: Path | None,
        weights_id: str,
        threads: int | None,
    ) -> None:
        self.device = device
        self.threads = threads
        self._network = network
        self._weights_path = weights_path
        self._weights_id = weights_id

    @property
    def weights_id(self) -> str:
        return self._weights_id

    def network(self) -> Any:
        """The network, loaded on first use and kept."""
        if self._network is None:
            assert self._weights_path is not None  # set whenever no network was given
            self._network = self.load(self._weights_path)
        return self._network

    def load(self, weights_path: Path) -> torch.nn.Module:
        """Load the network from its checkpoint."""
        raise NotImplementedError

    def prepare(self, images: Sequence[np.ndarray]) -> tuple[torch.Tensor, Any]:
        """The network's input batch for ``images``, and what :meth:`to_scene` needs of it."""
        raise NotImplementedError

    def precision(self) -> AbstractContextManager[Any]:
        """The context the forward pass runs in (autocast, or nothing)."""
        return nullcontext()

    def to_scene(
        self,
        output: Any,
        prepared: Any,
        images: Sequence[np.ndarray],
        settings: ReconstructionSettings,
    ) -> Scene:
        """The network's output as a scene of ``images``."""
        raise NotImplementedError

    def reconstruct(
        self,
        images: Sequence[np.ndarray],
        settings: ReconstructionSettings,
        progress: Progress | None = None,
    ) -> Scene:
        report = progress or (lambda stage: None)
        report("load")
        network = self.network()
        report("preprocess")
        batch, prepared = self.prepare(images)
        report("forward")
        if self.threads is not None and self.device.type == "cpu":
            torch.set_num_threads(self.threads)
        with torch.inference_mode(), self.precision():
            output = network(batch)
        report("filter")
        return self.to_scene(output, prepared, images, settings)
