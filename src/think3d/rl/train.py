"""``train(config)``: Think3D-RL on TRL's ``GRPOTrainer`` with ``environment_factory``.

TRL owns rollouts, tool-call parsing through the chat template, the tool-response mask,
the GRPO loss, distribution and checkpoints; think3d owns the environment (the agent's tool),
the rewards, the data and the configuration. Runs in-process or under ``accelerate launch``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from think3d._io import atomic_write_json
from think3d.agent.protocols import system_prompt, task_layout
from think3d.agent.toolset import ToolSet
from think3d.answers import offered_letters
from think3d.errors import InvalidInputError, MissingDependencyError
from think3d.rl.config import RLConfig
from think3d.rl.data import missing_scenes, read_rows
from think3d.rl.environment import environment_class
from think3d.rl.rewards import accuracy_reward, format_reward, zero_view_penalty

__all__ = [
    "build_dataset",
    "environment_name",
    "freeze_vision_tower",
    "reward_functions",
    "train",
    "use_tool_schemas",
]


def environment_name(num_images: int) -> str:
    """The environment (and tool schema) of a row with ``num_images`` input images: the
    schema's camera bound is the number of images, so each count is its own environment."""
    return f"cameras-{num_images}"


def build_dataset(rows: Sequence[dict[str, Any]], config: RLConfig) -> Any:
    """TRL rows whose prompt is evaluation's first two messages, built by the same code
    (:func:`~think3d.agent.protocols.system_prompt`, :func:`~think3d.agent.protocols.task_layout`):
    the system prompt, then the question with its options once and each labelled image; the
    images themselves go in ``images``, as evaluation sends them (the same JPEG at most
    :data:`~think3d.agent.episode.TASK_IMAGE_SIDE` pixels on its long side)."""
    from datasets import Dataset
    from PIL import Image

    from think3d.agent.episode import encode_task_images
    from think3d.images import decode_image

    tools = config.toolset() if config.tools else None
    records = []
    for row in rows:
        images = [
            Image.fromarray(decode_image(part.data))
            for part in encode_task_images(list(row["images"]))
        ]
        system = system_prompt(
            tools, len(images), config.max_renders, max_tool_calls=config.max_tool_calls
        )
        layout = task_layout(
            row["question"],
            row.get("options") or {},
            len(images),
            bool(row.get("options_in_question", False)),
        )
        # TRL's multimodal rows: {"type": "image"} placeholders in the prompt, filled in order
        # from the row's "images" column by the processor.
        content = [
            {"type": "text", "text": part} if isinstance(part, str) else {"type": "image"}
            for part in layout
        ]
        records.append(
            {
                "prompt": [
                    {"role": "system", "content": [{"type": "text", "text": system}]},
                    {"role": "user", "content": content},
                ],
                "images": images,
                "answer": row["answer"],
                # A string, not a list: every row of a datasets column must have one type.
                "letters": "".join(offered_letters(row.get("options") or {})),
                "scene": row["scene"] or "",  # reset(**row) receives it; "" for standard GRPO
                "id": row["id"],
                # TRL's multi-environment field: picks the factory, hence the tool schema.
                "environment": environment_name(len(images)),
            }
        )
    return Dataset.from_list(records)


def use_tool_schemas(trainer: Any, tools: ToolSet, counts: Sequence[int]) -> None:
    """Give each environment of ``trainer`` the evaluation's JSON schemas of the tools
    (:meth:`~think3d.agent.toolset.ToolSet.openai_schemas`, with their enums and bounds).

    TRL renders a tool's schema from the method's signature and docstring, which cannot say
    "mode is global or ego" or "camera 1 to N"; it renders (and parses replies with) whatever
    its per-environment tool list holds, and calls the environment's methods by name from a
    separate table. So the schemas replace the methods in that list: rendering and parsing
    see evaluation's schemas, calls still reach the methods. ``_env_tools`` is private to
    TRL, pinned exactly for this reason; a missing attribute fails loudly.
    """
    table = getattr(trainer, "_env_tools", None)
    if not isinstance(table, dict):
        raise MissingDependencyError(
            "this TRL has no per-environment tool list (GRPOTrainer._env_tools); install the "
            "version think3d pins: pip install 'think3d[rl]'"
        )
    for count in counts:
        table[environment_name(count)] = tools.openai_schemas(count)


def _turns(completion: Any) -> list[str]:
    """The assistant turns of a TRL completion, tool calls rewritten as ``<tool_call>`` text.

    TRL hands conversational completions to rewards with the calls already parsed into
    ``tool_calls``; the rewards judge the text the model wrote, so the calls are written back
    in the form the chat template produced them from.
    """
    if isinstance(completion, str):
        return [completion]
    turns = []
    for message in completion:
        if message.get("role") != "assistant":
            continue
        text = message.get("content") or ""
        if isinstance(text, list):
            text = "".join(part.get("text") or "" for part in text)
        for call in message.get("tool_calls") or []:
            function = call.get("function", {})
            text += (
                "<tool_call>"
                + json.dumps({"name": function.get("name"), "arguments": function.get("arguments")})
                + ("</tool_call>")
            )
        turns.append(text)
    return turns


def reward_functions(config: RLConfig) -> list[Any]:
    """TRL reward callables: accuracy and format (weighted by ``reward_weights``)."""

    def accuracy(completions, answer, letters, environments=None, **_: Any) -> list[float]:
        rewards = []
        for index, completion in enumerate(completions):
            turns = _turns(completion)
            value = accuracy_reward(turns[-1] if turns else "", answer[index], letters[index])
            if config.zero_view_weight and environments is not None:
                views = [e["view"] for e in environments[index].log if e.get("valid")]
                value += config.zero_view_weight * zero_view_penalty(views)
            rewards.append(value)
        return rewards

    def format(completions, letters, **_: Any) -> list[float]:
        return [format_reward(_turns(c), letters[i]) for i, c in enumerate(completions)]

    accuracy.__name__, format.__name__ = "accuracy", "format"
    return [accuracy, format]


def freeze_vision_tower(model: Any) -> int:
    """Freeze the vision encoder (and its merger); returns how many tensors were frozen."""
    frozen = 0
    for name, parameter in model.named_parameters():
        # Qwen-VL names its encoder "visual", LLaVA-style models "vision_tower"; the leading
        # dot keeps "visual" from matching inside other names ("contextual.").
        if ".visual." in f".{name}" or "vision_tower" in name:
            parameter.requires_grad_(False)
            frozen += 1
    if frozen == 0:
        raise InvalidInputError("freeze_vision: found no vision tower parameters in the model")
    return frozen


def train(
    config: RLConfig,
    *,
    trainer_class: Any = None,
    callbacks: Sequence[Any] = (),
    model: Any = None,
    environment_factory: Any = None,
) -> Any:
    """Train; returns the trainer (its ``state.log_history`` holds the logged metrics).

    Args:
        config: the run.
        trainer_class: a ``GRPOTrainer`` subclass (default ``GRPOTrainer``).
        callbacks: ``transformers`` trainer callbacks.
        model: an already loaded policy (else ``config.model`` is loaded).
        environment_factory: override of the environment factory (default: ``Think3DEnv``).
    """
    try:
        from transformers import AutoModelForImageTextToText
        from trl import GRPOConfig, GRPOTrainer
    except ImportError as exc:
        raise MissingDependencyError("training needs TRL: pip install 'think3d[rl]'") from exc
    from think3d.rl.processor import load_processor

    rows = read_rows(config.data)
    # A missing scene would fail inside a rollout hours in (TRL calls reset() lazily): check
    # every row now. Standard GRPO (tools off) never renders and needs none.
    missing = missing_scenes(rows) if config.tools else []
    if missing:
        raise InvalidInputError(
            f"{len(missing)} of {len(rows)} training scenes are not in the cache (first: "
            f"{missing[0]}); run `think3d rl build-data` with reconstruction before training"
        )
    processor = load_processor(config.model)
    policy = model or AutoModelForImageTextToText.from_pretrained(config.model)
    if config.freeze_vision:
        freeze_vision_tower(policy)
    factory: dict[str, Any] | None = None
    counts = sorted({len(row["images"]) for row in rows})
    if config.tools:
        environment = environment_class(config.toolset(), config.max_tool_calls)
        # TRL calls a factory once per rollout slot; the class holds the tool (views and Table
        # 3 row). One name per image count: each has its own schema (use_tool_schemas).
        make = environment_factory or (lambda: environment(config.max_renders, config.render_size))
        factory = {environment_name(count): make for count in counts}
    num_processes = _num_processes()
    plan = config.batch_plan(num_processes, len(rows))
    print(f"think3d train: {plan.describe()}", flush=True)
    print(
        f"think3d train: each turn ≤ {config.max_turn_tokens} tokens, the whole rollout ≤ "
        f"{config.completion_budget} (tool results included)",
        flush=True,
    )
    arguments = GRPOConfig(**config.grpo_arguments(num_processes))
    trainer = (trainer_class or GRPOTrainer)(
        model=policy,
        reward_funcs=reward_functions(config),
        args=arguments,
        train_dataset=build_dataset(rows, config),
        processing_class=processor,
        environment_factory=factory,
        callbacks=list(callbacks) or None,
    )
    if config.tools:
        use_tool_schemas(trainer, config.toolset(), counts)
    trainer.train()
    # TRL keeps the metrics in memory only; `think3d rl plot` reads them from this file.
    output = Path(config.output_dir)
    output.mkdir(parents=True, exist_ok=True)
    atomic_write_json(output / "log_history.json", trainer.state.log_history, indent=1)
    clipped = [
        e["completions/clipped_ratio"]
        for e in trainer.state.log_history
        if "completions/clipped_ratio" in e
    ]
    if clipped:
        print(
            f"think3d train: {100 * sum(clipped) / len(clipped):.1f} % of rollouts were cut "
            "short by the token budget (TRL's completions/clipped_ratio)",
            flush=True,
        )
    return trainer


def _num_processes() -> int:
    """Processes of this run: ``accelerate launch`` sets WORLD_SIZE (1 when run directly)."""
    try:
        return max(1, int(os.environ.get("WORLD_SIZE", "1")))
    except ValueError:
        return 1
