"""Tiny DA3 checkpoints in the released key layout (``model.`` prefix, the ray head's shared
LayerNorm stored once, a pose encoder the forward never uses), written by the tests."""

from __future__ import annotations

from pathlib import Path

import torch

from think3d.recon.da3.network import RAY_NORM, DA3Config, DA3Network

TINY = DA3Config(
    preset="custom",
    dim=64,
    depth=12,
    alt_start=4,
    out_layers=(5, 7, 9, 11),
    pos_grid=37,
    features=16,
    out_channels=(8, 16, 32, 64),
    camera_hidden=(32, 24),
)


def tiny_state(seed: int = 0, config: DA3Config = TINY) -> dict[str, torch.Tensor]:
    """The state dict a released file would hold for ``config``: random weights (scaled so
    activations stay in range), the shared LayerNorm once, ``cam_enc`` tensors included."""
    generator = torch.Generator().manual_seed(seed)
    network = DA3Network(config)
    state = {}
    for key, value in network.state_dict().items():
        if any(key.startswith(RAY_NORM.format(level=level)) for level in (1, 2, 3)):
            continue  # stored once, under level 0
        scale = 1.0 if key.endswith(("norm.weight", "norm1.weight", "norm2.weight")) else 0.2
        if key.startswith("head.scratch.output_conv"):
            scale = 0.02  # keeps exp(depth logits) finite
        tensor = torch.randn(value.shape, generator=generator) * scale
        if key.endswith(".gamma"):
            tensor = tensor.abs() + 0.1
        state[f"model.{key}"] = tensor.contiguous()
    state["model.cam_enc.pose_branch.0.weight"] = torch.randn(8, 9, generator=generator)
    state["model.cam_enc.token_norm.weight"] = torch.ones(config.dim)
    return state


def write_tiny(path: Path, seed: int = 0, **changes: torch.Tensor | None) -> Path:
    """Save a tiny checkpoint; ``changes`` replace (or, as ``None``, drop) tensors by name."""
    from safetensors.torch import save_file

    state = tiny_state(seed)
    for key, value in changes.items():
        if value is None:
            state.pop(key)
        else:
            state[key] = value
    save_file(state, str(path))
    return path
