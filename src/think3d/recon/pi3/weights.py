"""Finding and strictly loading the official Pi3 checkpoint.

The weights (``model.safetensors`` in the Hugging Face repo ``yyfz233/Pi3``, 3.8 GB, fp32)
are licensed **CC BY-NC 4.0** by their authors: think3d never redistributes them; users fetch
them, and non-commercial terms apply to their use.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import cast

import torch

from think3d.errors import InvalidInputError
from think3d.recon.checkpoints import (
    HubCheckpoint,
    load_strict,
    read_shapes,
    resolve_checkpoint,
    weights_fingerprint,
)
from think3d.recon.pi3.network import Pi3, Pi3Config

__all__ = [
    "PI3_CHECKPOINT",
    "PI3_FILENAME",
    "PI3_REPO",
    "WEIGHTS_ENV",
    "load_pi3",
    "resolve_weights",
    "weights_fingerprint",
]

PI3_REPO = "yyfz233/Pi3"
PI3_FILENAME = "model.safetensors"
WEIGHTS_ENV = "THINK3D_PI3_WEIGHTS"
PI3_CHECKPOINT = HubCheckpoint(
    name="Pi3",
    repo=PI3_REPO,
    filename=PI3_FILENAME,
    size="3.8 GB",
    licence="CC BY-NC 4.0",
    env=WEIGHTS_ENV,
)


def resolve_weights(weights: str | os.PathLike[str] | None = None) -> Path:
    """The checkpoint to use: ``weights``, else ``$THINK3D_PI3_WEIGHTS``, else the Hugging Face
    hub (its cache; ``HF_HUB_OFFLINE=1`` is respected).

    Raises:
        MissingWeightsError: nothing found; the message says how to get the file.
    """
    return resolve_checkpoint(PI3_CHECKPOINT, weights)


def load_pi3(
    weights: str | os.PathLike[str] | None = None,
    device: str | torch.device = "cpu",
    dtype: torch.dtype = torch.float32,
) -> Pi3:
    """Build a Pi3 network from a checkpoint and load it **strictly**.

    The architecture (depths, widths) is read from the checkpoint's shapes, so the released
    1210-tensor file and smaller test or pruned checkpoints both load.

    Args:
        weights: a ``.safetensors`` path; ``None`` resolves it (see :func:`resolve_weights`).
        device: where the network runs.
        dtype: storage and compute dtype of the trunk (encoder and decoder); the heads and the
            pose maths stay in fp32 (bf16 on GPU is the reference setting).

    Raises:
        MissingWeightsError: no checkpoint.
        InvalidInputError: a missing, unexpected or mis-shaped tensor, named.
    """
    path = resolve_weights(weights)
    shapes = read_shapes(path)
    try:
        config = Pi3Config.from_shapes(shapes)
    except KeyError as exc:
        raise InvalidInputError(f"{path}: not a Pi3 checkpoint (missing tensor {exc})") from None
    model = cast(
        Pi3, load_strict(lambda: Pi3(config), path, shapes, network="the Pi3 architecture")
    )
    model.to(device)
    model.encoder.to(dtype)
    model.decoder.to(dtype)
    return model
