"""Model spec strings: one string selects a backend, a model and a server.

* ``openai:gpt-4.1``: OpenAI's API; key from ``--api-key`` or ``OPENAI_API_KEY``.
* ``openai:Qwen/Qwen3-VL-4B-Instruct@http://localhost:8000/v1``: any OpenAI-compatible server
  (vLLM, SGLang); the key is optional (``OPENAI_API_KEY`` if set).
* ``gemini:gemini-2.5-pro``: Google's OpenAI-compatible endpoint; key from ``GEMINI_API_KEY``.
* ``hf:Qwen/Qwen3-VL-4B-Instruct``: local transformers (``think3d[local]``).
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass

from think3d._redact import redact_text, register_secret, register_url_credentials
from think3d.errors import InvalidInputError, MissingCredentialsError, MissingDependencyError
from think3d.limits import MAX_TURN_TOKENS
from think3d.models.base import Model, ProtocolName
from think3d.models.retry import RetryPolicy

__all__ = ["GEMINI_BASE_URL", "ModelSpec", "create_model", "parse_model_spec"]

GEMINI_BASE_URL = "https://generativelanguage.googleapis.com/v1beta/openai/"
logger = logging.getLogger(__name__)
_KEY_VARIABLES = {"openai": "OPENAI_API_KEY", "gemini": "GEMINI_API_KEY"}


@dataclass(frozen=True)
class ModelSpec:
    backend: str
    model: str
    base_url: str | None = None

    @property
    def default_protocol(self) -> ProtocolName:
        """Open models served locally speak the text protocol of their chat template."""
        return "text" if self.backend == "hf" else "native"


def parse_model_spec(spec: str) -> ModelSpec:
    """``backend:model[@base_url]``; raises with the accepted forms on anything else."""
    backend, _, rest = spec.partition(":")
    if backend not in ("openai", "gemini", "hf") or not rest:
        raise InvalidInputError(
            f"model: {redact_text(spec)!r} is not a model spec; use openai:MODEL, "
            "openai:MODEL@http://host:port/v1, gemini:MODEL or hf:REPO_OR_PATH"
        )
    model, _, base_url = rest.partition("@")
    if backend == "gemini":
        base_url = base_url or GEMINI_BASE_URL
    return ModelSpec(backend=backend, model=model, base_url=base_url or None)


def resolve_api_key(spec: ModelSpec, api_key: str | None) -> str:
    """The key to send; a missing key for a hosted API fails now, before any work.

    A key goes only where it was meant to go: ``api_key`` (``--api-key``) to the spec's own
    URL, which the same command names; ``OPENAI_API_KEY`` to OpenAI's API, or to the URL
    that ``OPENAI_BASE_URL`` names (the pair the openai SDK reads); ``GEMINI_API_KEY`` to
    Google's endpoint. Any other server gets the placeholder ``EMPTY``: a spec typed
    anywhere (a page driving the viewer, a config file) never sends the user's keys to a
    server it names.
    """
    if spec.backend == "hf":
        return ""
    variable = _KEY_VARIABLES[spec.backend]
    hosted = spec.base_url is None or (
        spec.backend == "gemini" and _same_url(spec.base_url, GEMINI_BASE_URL)
    )
    configured = spec.backend == "openai" and _same_url(
        spec.base_url, os.environ.get("OPENAI_BASE_URL")
    )
    key = api_key
    if not key:
        environment_key = os.environ.get(variable)
        if hosted or configured:
            key = environment_key
        elif environment_key:
            logger.info(
                "%s is not sent to %s (not the URL it is configured for); pass --api-key, or "
                "set OPENAI_BASE_URL to that URL",
                variable,
                redact_text(spec.base_url or ""),
            )
    register_secret(key)  # never written down, wherever a server repeats it
    register_url_credentials(spec.base_url)
    if not key and hosted:
        raise MissingCredentialsError(
            f"model {spec.backend}:{spec.model} needs an API key: pass --api-key or set "
            f"{variable}; for a local server use openai:MODEL@http://localhost:8000/v1"
        )
    return key or "EMPTY"  # local OpenAI-compatible servers accept any key


def _same_url(a: str | None, b: str | None) -> bool:
    return bool(a and b) and a.rstrip("/") == b.rstrip("/")  # type: ignore[union-attr]


def create_model(
    spec: str | ModelSpec,
    *,
    api_key: str | None = None,
    timeout: float = 120.0,
    temperature: float | None = 0.0,
    max_tokens: int | None = MAX_TURN_TOKENS,
    retry: RetryPolicy | None = None,
) -> Model:
    """Build the model a spec names (checks credentials first)."""
    parsed = parse_model_spec(spec) if isinstance(spec, str) else spec
    key = resolve_api_key(parsed, api_key)
    if parsed.backend == "hf":
        from think3d.models.local import TransformersChatModel

        return TransformersChatModel(
            parsed.model, temperature=temperature, max_new_tokens=max_tokens or MAX_TURN_TOKENS
        )
    try:
        import openai
    except ImportError as exc:
        raise MissingDependencyError(
            "OpenAI-compatible models need the openai package: pip install 'think3d[agent]'"
        ) from exc
    from think3d.models.openai_chat import OpenAIChatModel

    client = openai.OpenAI(api_key=key, base_url=parsed.base_url, timeout=timeout, max_retries=0)
    return OpenAIChatModel(
        client, parsed.model, temperature=temperature, max_tokens=max_tokens, retry=retry
    )
