"""VLM clients behind one interface: ``generate(messages, tools) -> ModelReply``."""

from think3d.models.base import ImagePart, Message, Model, ModelReply, TextPart, ToolCall, Usage
from think3d.models.retry import RetryPolicy
from think3d.models.spec import ModelSpec, create_model, parse_model_spec

__all__ = [
    "ImagePart",
    "Message",
    "Model",
    "ModelReply",
    "ModelSpec",
    "RetryPolicy",
    "TextPart",
    "ToolCall",
    "Usage",
    "create_model",
    "parse_model_spec",
]
