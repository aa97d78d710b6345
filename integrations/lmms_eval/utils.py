"""lmms-eval glue for think3d's local BLINK Multi-view task: the prompt, the extractor and the
metric are lmms-eval's own BLINK task's (imported, not copied); only the images differ, since a
parquet file read without the hub's dataset features holds each image as ``{"bytes", "path"}``."""

from __future__ import annotations

import io
import re
from typing import Any

from lmms_eval.tasks.blink.utils import (  # noqa: F401  (the task YAML names them)
    blink_aggregate_results,
    blink_doc_to_text,
    blink_process_results,
)
from PIL import Image


def blink_doc_to_visual(doc: dict[str, Any]) -> list[Image.Image]:
    """The item's images, image_1 first, as RGB (decoded from their stored bytes)."""
    images = []
    for key in sorted(k for k in doc if re.fullmatch(r"image_\d+", k)):
        value = doc[key]
        if value is None:
            continue
        if isinstance(value, dict):
            value = Image.open(io.BytesIO(value["bytes"]))
        images.append(value.convert("RGB"))
    return images
