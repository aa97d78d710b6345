"""Finding and strictly loading the official Pi3 checkpoint.

The weights (``model.safetensors`` in the Hugging Face repo ``yyfz233/Pi3``, 3.8 GB, fp32)
are licensed **CC BY-NC 4.0** by their authors: think3d never redistributes them; users fetch
them, and non-commercial terms apply to their use.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import torch

from think3d.errors import InvalidInputError, MissingDependencyError, MissingWeightsError
from think3d.recon.pi3.network import Pi3, Pi3Config

__all__ = [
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
_DOWNLOAD_URL = f"https://huggingface.co/{PI3_REPO}/resolve/main/{PI3_FILENAME}"


def resolve_weights(weights: str | os.PathLike[str] | None = None) -> Path:
    """The checkpoint to use: ``weights``, else ``$THINK3D_PI3_WEIGHTS``, else the Hugging Face
    hub (its cache; ``HF_HUB_OFFLINE=1`` is respected).

    Raises:
        MissingWeightsError: nothing found; the message says how to get the file.
    """
    chosen = weights if weights is not None else os.environ.get(WEIGHTS_ENV)
    if chosen:
        path = Path(chosen).expanduser()
        if not path.is_file():
            raise MissingWeightsError(
                f"Pi3 weights: {path} does not exist; download {_DOWNLOAD_URL} (CC BY-NC 4.0) "
                f"and pass its path with --weights or {WEIGHTS_ENV}"
            )
        return path
    try:
        from huggingface_hub import hf_hub_download
    except ImportError as exc:
        raise MissingDependencyError(
            "downloading Pi3 weights needs huggingface_hub: pip install 'think3d[recon]'"
        ) from exc
    try:
        return Path(hf_hub_download(repo_id=PI3_REPO, filename=PI3_FILENAME))
    except Exception as exc:  # offline, no network, gated, missing: one actionable message
        raise MissingWeightsError(
            f"Pi3 weights are not available ({type(exc).__name__}); download {_DOWNLOAD_URL} "
            f"(3.8 GB, licence CC BY-NC 4.0) and pass --weights PATH or set {WEIGHTS_ENV}, or "
            f"run online once so huggingface_hub caches {PI3_REPO}"
        ) from None


def weights_fingerprint(path: Path) -> str:
    """A cheap content id for cache keys: name, size and SHA-256 of the first and last MiB."""
    size = path.stat().st_size
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        digest.update(handle.read(1 << 20))
        handle.seek(max(0, size - (1 << 20)))
        digest.update(handle.read(1 << 20))
    return f"{path.name}:{size}:{digest.hexdigest()[:16]}"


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
    try:
        from safetensors import safe_open
        from safetensors.torch import load_file
    except ImportError as exc:
        raise MissingDependencyError("Pi3 needs safetensors: pip install 'think3d[recon]'") from exc
    path = resolve_weights(weights)
    with safe_open(str(path), framework="pt") as handle:
        shapes = {key: tuple(handle.get_slice(key).get_shape()) for key in handle.keys()}  # noqa: SIM118
    try:
        config = Pi3Config.from_shapes(shapes)
    except KeyError as exc:
        raise InvalidInputError(f"{path}: not a Pi3 checkpoint (missing tensor {exc})") from None
    with torch.device("meta"):
        model = Pi3(config)
    expected = {key: tuple(value.shape) for key, value in model.state_dict().items()}
    missing = sorted(set(expected) - set(shapes))
    unexpected = sorted(set(shapes) - set(expected))
    if missing or unexpected:
        raise InvalidInputError(
            f"{path}: does not match the Pi3 architecture; missing: {_listing(missing)}; "
            f"unexpected: {_listing(unexpected)}"
        )
    wrong = [
        f"{key} {shapes[key]} (expected {expected[key]})"
        for key in expected
        if shapes[key] != expected[key]
    ]
    if wrong:
        raise InvalidInputError(f"{path}: mis-shaped tensors: {_listing(wrong)}")
    state = load_file(str(path), device="cpu")
    model.load_state_dict(state, strict=True, assign=True)
    model.eval().requires_grad_(False)
    model.to(device)
    model.encoder.to(dtype)
    model.decoder.to(dtype)
    return model


def _listing(items: list[str], limit: int = 8) -> str:
    if not items:
        return "none"
    shown = ", ".join(items[:limit])
    return shown + (f" and {len(items) - limit} more" if len(items) > limit else "")
