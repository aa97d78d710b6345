"""Image input and output: RGB on entry (never BGR), fast encodings for models, atomic saves."""

from __future__ import annotations

import io
import os
import warnings
from pathlib import Path
from typing import Literal

import numpy as np
from PIL import Image, UnidentifiedImageError

from think3d._checks import check_array
from think3d._io import atomic_write_bytes
from think3d.errors import InvalidInputError
from think3d.limits import MAX_IMAGE_PIXELS

__all__ = ["ImageFormat", "decode_image", "encode_image", "load_image", "save_image"]

ImageFormat = Literal["jpeg", "png"]


def load_image(source: str | os.PathLike[str] | Image.Image | np.ndarray) -> np.ndarray:
    """Read an image as ``(H, W, 3)`` uint8 RGB.

    Args:
        source: a file path, a PIL image (any mode) or an array: ``(H, W, 3)`` uint8 RGB or
            float RGB in [0, 1], or ``(H, W)`` grayscale.

    Raises:
        InvalidInputError: the file is missing or not an image, or the array is malformed.
    """
    if isinstance(source, np.ndarray):
        array = source
        if array.ndim == 2:
            array = np.repeat(array[:, :, None], 3, axis=2)
        array = check_array("image", array, ("H", "W", 3))
        if array.dtype == np.uint8:
            return np.ascontiguousarray(array)
        if array.dtype.kind == "f":
            if array.min() < 0 or array.max() > 1:
                raise InvalidInputError("image: float images must hold RGB in [0, 1]")
            return np.round(array * 255).astype(np.uint8)
        raise InvalidInputError(f"image: expected uint8 or float RGB, got {array.dtype}")
    if isinstance(source, Image.Image):
        return np.asarray(source.convert("RGB"))
    path = Path(source)
    if not path.is_file():
        raise InvalidInputError(f"{path}: no such image file")
    return _decode(path, str(path))


def decode_image(data: bytes, name: str = "image") -> np.ndarray:
    """Encoded image bytes (from a data set's table, say) as ``(H, W, 3)`` uint8 RGB, with the
    same checks as :func:`load_image`; ``name`` is what an error calls it."""
    return _decode(io.BytesIO(data), name)


def _decode(source: Path | io.BytesIO, name: str) -> np.ndarray:
    """Decode with the pixel limit checked from the header, before any pixel is decoded.

    Pillow's own guard warns at 89M pixels and raises at twice that; ours is lower and its
    message says what the limit is.
    """
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            with Image.open(source) as image:
                pixels = image.width * image.height
                if pixels > MAX_IMAGE_PIXELS:
                    size = f"{image.width}x{image.height} = {pixels:,} pixels"
                    raise InvalidInputError(_too_large(name, size))
                return np.asarray(image.convert("RGB"))
    except InvalidInputError:
        raise
    except (Image.DecompressionBombError, Image.DecompressionBombWarning) as exc:
        raise InvalidInputError(_too_large(name, str(exc).split(",")[0])) from None
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError, EOFError) as exc:
        # Pillow raises all of these for damaged files of one format or another.
        raise InvalidInputError(f"{name}: not a readable image ({exc})") from None


def _too_large(name: str, size: str) -> str:
    return (
        f"{name}: {size}; think3d reads images of at most {MAX_IMAGE_PIXELS:,} pixels "
        "(think3d.limits.MAX_IMAGE_PIXELS)"
    )


def encode_image(image: np.ndarray, format: ImageFormat = "jpeg", *, quality: int = 90) -> bytes:
    """Encode an RGB image for a model or a file, in a few milliseconds.

    Args:
        image: ``(H, W, 3)`` uint8 RGB.
        format: ``"jpeg"`` (``quality``, 4:2:0) or ``"png"`` (zlib level 1: fast, lossless).

    Returns:
        The encoded bytes.
    """
    image = check_array("image", image, ("H", "W", 3))
    if image.dtype != np.uint8:
        raise InvalidInputError(f"image: expected uint8 RGB, got {image.dtype}")
    buffer = io.BytesIO()
    pil = Image.fromarray(image)
    if format == "jpeg":
        pil.save(buffer, format="JPEG", quality=quality)
    elif format == "png":
        pil.save(buffer, format="PNG", compress_level=1)
    else:
        raise InvalidInputError(f"format: {format!r} is not supported; use 'jpeg' or 'png'")
    return buffer.getvalue()


def save_image(image: np.ndarray, path: str | os.PathLike[str]) -> Path:
    """Save an RGB image atomically; the format follows the suffix (.png, .jpg/.jpeg)."""
    path = Path(path)
    suffix = path.suffix.lower()
    formats: dict[str, ImageFormat] = {".png": "png", ".jpg": "jpeg", ".jpeg": "jpeg"}
    if suffix not in formats:
        raise InvalidInputError(f"{path}: unsupported image suffix {suffix!r}; use .png or .jpg")
    atomic_write_bytes(path, encode_image(image, formats[suffix]))
    return path
