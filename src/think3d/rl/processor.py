"""A Qwen-VL style processor (image processor + tokenizer) for TRL's VLM path.

Qwen's own ``Qwen3VLProcessor`` also builds a video processor, which needs torchvision; this
project's PyTorch has none beside it. This processor does the image half of Qwen's job: the
image processor prepares pixels and each ``<|image_pad|>`` placeholder is expanded to the
number of merged patches of its image. It is used only when ``AutoProcessor`` cannot load.
"""

from __future__ import annotations

from typing import Any, ClassVar

from transformers import ProcessorMixin
from transformers.feature_extraction_utils import BatchFeature

__all__ = ["QwenImageTextProcessor", "load_processor"]

_IMAGE_PAD = "<|image_pad|>"
_SLOT = "\x00think3d-image-slot\x00"


class QwenImageTextProcessor(ProcessorMixin):
    attributes: ClassVar[list[str]] = ["image_processor", "tokenizer"]
    image_processor_class = "AutoImageProcessor"
    tokenizer_class = "AutoTokenizer"

    def __init__(
        self,
        image_processor: Any = None,
        tokenizer: Any = None,
        chat_template: str | None = None,
        **kwargs: Any,
    ) -> None:
        self.image_token = _IMAGE_PAD
        self.image_token_id = tokenizer.convert_tokens_to_ids(_IMAGE_PAD)
        super().__init__(image_processor, tokenizer, chat_template=chat_template)

    def __call__(self, images: Any = None, text: Any = None, **kwargs: Any) -> BatchFeature:
        texts = [text] if isinstance(text, str) else list(text or [])
        image_inputs: dict[str, Any] = {}
        flat = _flatten(images)
        if flat:
            image_inputs = dict(self.image_processor(images=flat, return_tensors="pt"))
            merge = int(getattr(self.image_processor, "merge_size", 2)) ** 2
            grids = iter(image_inputs["image_grid_thw"])
            expanded = []
            for value in texts:
                while _IMAGE_PAD in value:
                    count = int(next(grids).prod()) // merge
                    value = value.replace(_IMAGE_PAD, _SLOT * count, 1)
                expanded.append(value.replace(_SLOT, _IMAGE_PAD))
            texts = expanded
        return_tensors = kwargs.get("return_tensors")
        text_inputs = self.tokenizer(
            texts,
            return_tensors=return_tensors,
            padding=kwargs.get("padding", False),
            padding_side=kwargs.get("padding_side") or "right",
            add_special_tokens=kwargs.get("add_special_tokens", True),
        )
        return BatchFeature(data={**text_inputs, **image_inputs}, tensor_type=return_tensors)

    def batch_decode(self, *args: Any, **kwargs: Any) -> Any:
        return self.tokenizer.batch_decode(*args, **kwargs)

    def decode(self, *args: Any, **kwargs: Any) -> Any:
        return self.tokenizer.decode(*args, **kwargs)


def _flatten(images: Any) -> list[Any]:
    if images is None:
        return []
    if not isinstance(images, list | tuple):
        return [images]
    flat: list[Any] = []
    for item in images:
        flat += _flatten(item) if isinstance(item, list | tuple) else [item]
    return [image for image in flat if image is not None]


def load_processor(model: str) -> Any:
    """``AutoProcessor`` when it loads; else the image + tokenizer processor above."""
    from transformers import AutoImageProcessor, AutoProcessor, AutoTokenizer

    try:
        processor = AutoProcessor.from_pretrained(model)
        if isinstance(processor, ProcessorMixin):
            return processor
    except Exception:  # Qwen's processor needs torchvision for its video half
        pass
    tokenizer = AutoTokenizer.from_pretrained(model)
    return QwenImageTextProcessor(
        AutoImageProcessor.from_pretrained(model), tokenizer, chat_template=tokenizer.chat_template
    )
