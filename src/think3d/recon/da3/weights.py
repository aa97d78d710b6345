"""Finding and strictly loading the released Depth Anything 3 checkpoints.

DA3-SMALL (34 M parameters) and DA3-BASE (135 M) are **Apache-2.0**
(``depth-anything/DA3-SMALL``, ``depth-anything/DA3-BASE``). DA3-LARGE and DA3-GIANT are
CC BY-NC 4.0 (non-commercial); think3d neither downloads nor builds them.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import cast

import torch

from think3d.errors import InvalidInputError
from think3d.recon.base import Preset
from think3d.recon.checkpoints import HubCheckpoint, load_strict, read_shapes, resolve_checkpoint
from think3d.recon.da3.network import RAY_NORM, DA3Config, DA3Network

__all__ = ["DA3_CHECKPOINTS", "WEIGHTS_ENV", "Preset", "load_da3", "resolve_weights"]

WEIGHTS_ENV = "THINK3D_DA3_WEIGHTS"
DA3_CHECKPOINTS: dict[str, HubCheckpoint] = {
    "small": HubCheckpoint(
        name="DA3-SMALL",
        repo="depth-anything/DA3-SMALL",
        filename="model.safetensors",
        size="0.14 GB",
        licence="Apache-2.0",
        env=WEIGHTS_ENV,
    ),
    "base": HubCheckpoint(
        name="DA3-BASE",
        repo="depth-anything/DA3-BASE",
        filename="model.safetensors",
        size="0.54 GB",
        licence="Apache-2.0",
        env=WEIGHTS_ENV,
    ),
}
_PREFIX = "model."
# Tensors the image-only forward never uses: the encoder of known camera poses.
_IGNORED = ("cam_enc.",)


def resolve_weights(
    weights: str | os.PathLike[str] | None = None, preset: Preset = "small"
) -> Path:
    """``weights`` (a file or a folder with ``model.safetensors``), else ``$THINK3D_DA3_WEIGHTS``,
    else the preset's hub repo (its cache; ``HF_HUB_OFFLINE=1`` is respected)."""
    if preset not in DA3_CHECKPOINTS:
        raise InvalidInputError(f"preset: {preset!r}; use 'small' or 'base'")
    return resolve_checkpoint(DA3_CHECKPOINTS[preset], weights)


def load_da3(
    weights: str | os.PathLike[str],
    device: str | torch.device = "cpu",
    dtype: torch.dtype = torch.float32,
) -> DA3Network:
    """Build the DA3 network a checkpoint describes and load it **strictly**.

    The preset is read from the tensors (the ViT width: 384 SMALL, 768 BASE). Every tensor of
    the file is consumed (the pose encoder ``cam_enc`` is accounted for and not loaded: this
    forward never takes known poses), every parameter comes from the file, and the ray head's
    one LayerNorm, stored once under level 0, fills all four levels that share it.

    Raises:
        InvalidInputError: not a SMALL/BASE checkpoint; a missing, unexpected or mis-shaped
            tensor, named.
    """
    path = Path(weights)
    if path.is_dir():
        path = path / "model.safetensors"
    if not path.is_file():
        raise InvalidInputError(f"{path}: no DA3 checkpoint there")
    shapes = read_shapes(path)
    stripped = {key.removeprefix(_PREFIX): shape for key, shape in shapes.items()}
    try:
        config = DA3Config.from_shapes(stripped)
    except KeyError as exc:
        raise InvalidInputError(f"{path}: not a DA3 checkpoint (missing tensor {exc})") from None
    except ValueError as exc:
        raise InvalidInputError(f"{path}: {exc}") from None
    shared = RAY_NORM.format(level=0)
    aliases = {
        f"{RAY_NORM.format(level=level)}.{name}": f"{shared}.{name}"
        for level in (1, 2, 3)
        for name in ("weight", "bias")
    }
    model = load_strict(
        lambda: DA3Network(config),
        path,
        shapes,
        prefix=_PREFIX,
        aliases=aliases,
        ignored_prefixes=_IGNORED,
        network=f"the DA3-{config.preset.upper()} architecture",
    )
    return cast(DA3Network, model.to(device=device, dtype=dtype))
