"""Think3D-RL settings: one YAML file. Each default says where it comes from (:data:`SOURCES`):
the paper, the authors' paper-era training script (``train/train_grpo.sh`` of their public
``spagent`` repository at commit 906c9b7), the earlier public version of the paper's
supplement, or our choice where all are silent.

The script and the earlier supplement agree on rollout temperature 0.6 and gradient-norm
clipping 0.5; they disagree on the KL coefficient (script 0.001, supplement 0.05). We follow
the script (it is what ran); the supplement's weight decay 0.1 and clip ε 0.2 are taken from
it, as the script sets neither (ε 0.2 is also TRL's default).

Batch: the paper trains "on 8 H200 GPUs with a batch size of 8 and gradient accumulation of 4"
and 8 rollouts per prompt. We read the batch as *global* and counted in completions (8 rollouts
of one prompt per micro-step, 4 micro-steps per optimizer step: 32 completions = 4 prompts per
step, ≈ 245 steps for 977 items), so ``global_batch_size`` is split over the processes:
``per_device_train_batch_size = global_batch_size / num_processes``. The same config then gives
the same optimisation on 1 GPU and on 8.

Token budget: the authors' 1,024-token limit was per model turn (one round), so we cap each
generation at ``max_turn_tokens``. In TRL a tool result (its text and image tokens) is part of
the completion and counts towards ``max_completion_length``, the whole rollout's budget; by
default it is derived so that K renders never crowd out a turn: (K + 1) turns of
``max_turn_tokens`` plus K renders of about (render_size / 32)² + 40 tokens each (Qwen3-VL: 16-px
patches merged 2 × 2, plus the caption). TRL logs the share of rollouts cut short as
``completions/clipped_ratio``; :func:`~think3d.rl.train.train` prints it at the end.
"""

from __future__ import annotations

import dataclasses
import math
import os
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from think3d.agent.build import build_tool
from think3d.agent.tools import RENDER_SIZE, ToolSpec, ViewPreset
from think3d.agent.toolset import DEFAULT_MAX_TOOL_CALLS, ToolSet
from think3d.errors import InvalidInputError
from think3d.limits import MAX_RENDER_SIDE, MAX_TURN_TOKENS, echo

__all__ = ["SOURCES", "BatchPlan", "RLConfig", "load_config"]

# Where each default comes from; the YAML files in configs/ repeat it beside each value.
SOURCES = {
    "model": "paper (Qwen3-VL-4B-Instruct)",
    "max_renders": "paper (K = 3)",
    "num_generations": "paper (8 rollouts per step)",
    "global_batch_size": "paper (batch size 8, read as global completions)",
    "gradient_accumulation_steps": "paper (4)",
    "learning_rate": "paper (1e-6)",
    "lr_scheduler_type": "paper (cosine)",
    "warmup_ratio": "paper (5 %)",
    "num_train_epochs": "paper (one epoch)",
    "max_turn_tokens": "paper (1,024, per round as in the authors' code)",
    "freeze_vision": "paper (vision encoder frozen, LM fully fine-tuned)",
    "format_weight": "paper (lambda_fmt = 1)",
    "loss_type": "paper (GRPO)",
    "render_size": "ours (the evaluation's render size, so training sees evaluation's inputs)",
    "tool_set": "paper (render_view alone; `spatial` adds the geometry tools, ours)",
    "max_tool_calls": "ours (the evaluation's text-tool budget; used only with text tools)",
    "views": "ours (the evaluation default; 'paper' for Eq. 3/4 literally)",
    "max_completion_length": "ours (derived from max_turn_tokens, K and render_size)",
    "beta": "authors' script (0.001; the earlier supplement says 0.05)",
    "temperature": "authors' script and earlier supplement (0.6)",
    "repetition_penalty": "authors' script (1.1)",
    "max_grad_norm": "authors' script and earlier supplement (0.5)",
    "weight_decay": "earlier supplement (0.1; the script sets none)",
    "epsilon": "earlier supplement (clip ε 0.2; also TRL's default)",
    "zero_view_weight": "ours (an optional (0, 0)-view penalty, off)",
}


@dataclass(frozen=True)
class BatchPlan:
    """How the global batch falls onto ``num_processes`` processes."""

    num_processes: int
    per_device_batch: int
    completions_per_step: int
    prompts_per_step: int
    steps_per_epoch: int
    total_steps: int

    def describe(self) -> str:
        return (
            f"{self.num_processes} process(es) × {self.per_device_batch} completions per device "
            f"per micro-step; effective batch {self.completions_per_step} completions = "
            f"{self.prompts_per_step} prompts per optimizer step; {self.total_steps} steps "
            f"({self.steps_per_epoch} per epoch)"
        )


@dataclass(frozen=True)
class RLConfig:
    """The training run (see :data:`SOURCES` for where each default comes from).

    Args:
        model: hub id or folder of the policy.
        data: the JSONL written by ``think3d rl build-data``.
        output_dir: checkpoints, logs and the reward curves.
        tools: ``False`` is the "standard GRPO" baseline (same data, no tool).
        max_renders: the budget K.
        render_size: long side of renders in pixels (the evaluation's, by default).
        view_preset: ``"ours"`` or ``"paper"`` views (as ``think3d eval --views``).
        tool_set: the tools rollouts offer (as ``think3d eval --tools``): ``think3d``,
            ``spatial`` or a comma-separated list.
        max_tool_calls: the text tools' budget, besides K (as ``--max-tool-calls``).
        num_generations: rollouts per prompt (GRPO group size).
        global_batch_size: completions per micro-step over all processes.
        gradient_accumulation_steps: micro-steps per optimizer step.
        learning_rate, lr_scheduler_type, warmup_ratio, num_train_epochs: the schedule.
        max_turn_tokens: cap on each model turn's generated tokens.
        max_completion_length: the whole rollout's budget, tool results included (``None``:
            derived, see the module docstring).
        temperature: rollout sampling temperature.
        repetition_penalty: rollout repetition penalty (1.0: none).
        loss_type, beta: TRL's GRPO loss variant and KL coefficient, stated explicitly.
        epsilon: the PPO clip range ε.
        max_grad_norm, weight_decay: gradient-norm clipping and AdamW weight decay.
        format_weight: λ_fmt.
        zero_view_weight: weight of the optional (0, 0)-view penalty (off).
        freeze_vision: keep the vision tower fixed, fine-tune the language model fully.
        use_vllm: generate with vLLM (``vllm_mode`` "colocate" or "server").
        bf16: train in bf16 (GPU).
        max_steps: stop early (-1: the epochs).
        seed: everything seeded.
        logging_steps: how often metrics are logged.
        extra: any other ``GRPOConfig`` field, passed through.
    """

    model: str = "Qwen/Qwen3-VL-4B-Instruct"
    data: str = "runs/rl/train.jsonl"
    output_dir: str = "runs/rl/think3d"
    tools: bool = True
    max_renders: int = 3
    render_size: int = RENDER_SIZE
    view_preset: ViewPreset = "ours"
    tool_set: str = "think3d"
    max_tool_calls: int = DEFAULT_MAX_TOOL_CALLS
    num_generations: int = 8
    global_batch_size: int = 8
    gradient_accumulation_steps: int = 4
    learning_rate: float = 1e-6
    lr_scheduler_type: str = "cosine"
    warmup_ratio: float = 0.05
    num_train_epochs: float = 1.0
    max_turn_tokens: int = MAX_TURN_TOKENS
    max_completion_length: int | None = None
    temperature: float = 0.6
    repetition_penalty: float = 1.1
    loss_type: str = "grpo"
    beta: float = 0.001
    epsilon: float = 0.2
    max_grad_norm: float = 0.5
    weight_decay: float = 0.1
    format_weight: float = 1.0
    zero_view_weight: float = 0.0
    freeze_vision: bool = True
    use_vllm: bool = False
    vllm_mode: str = "colocate"
    bf16: bool = True
    max_steps: int = -1
    seed: int = 0
    logging_steps: int = 1
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _check_types(self)
        for name in (
            "num_generations",
            "global_batch_size",
            "gradient_accumulation_steps",
            "max_turn_tokens",
            "logging_steps",
        ):
            if getattr(self, name) < 1:
                raise InvalidInputError(f"{name}: must be ≥ 1, got {getattr(self, name)}")
        if self.max_renders < 0:
            raise InvalidInputError("max_renders: must be ≥ 0")
        if not 0 <= self.max_tool_calls <= 64:
            raise InvalidInputError("max_tool_calls: must be 0 to 64")
        if not 16 <= self.render_size <= MAX_RENDER_SIDE:
            raise InvalidInputError(f"render_size: must be 16 to {MAX_RENDER_SIDE}")
        if self.max_completion_length is not None and self.max_completion_length < 1:
            raise InvalidInputError("max_completion_length: must be ≥ 1 (or null: derived)")
        for name in (
            "learning_rate",
            "num_train_epochs",
            "temperature",
            "repetition_penalty",
            "epsilon",
            "max_grad_norm",
        ):
            if getattr(self, name) <= 0:
                raise InvalidInputError(f"{name}: must be > 0, got {getattr(self, name)}")
        for name in ("beta", "weight_decay"):
            if getattr(self, name) < 0:
                raise InvalidInputError(f"{name}: must be ≥ 0, got {getattr(self, name)}")
        if (self.global_batch_size * self.gradient_accumulation_steps) % self.num_generations:
            raise InvalidInputError(
                f"global_batch_size × gradient_accumulation_steps ({self.global_batch_size} × "
                f"{self.gradient_accumulation_steps}) must be a multiple of num_generations "
                f"({self.num_generations}), so that each optimizer step holds whole groups"
            )
        self.toolset()  # validates views and tool names

    def tool(self) -> ToolSpec:
        """The render tool rollouts use (the evaluation's, with these views)."""
        return build_tool(view_preset=self.view_preset)

    def toolset(self) -> ToolSet:
        """The tools rollouts offer (the evaluation's :class:`ToolSet` of that name)."""
        return ToolSet.parse(self.tool_set, self.tool())

    @property
    def text_tool_calls(self) -> int:
        """The text tools' budget when the set has any, else 0."""
        return self.max_tool_calls if self.toolset().text_tools else 0

    @property
    def completion_budget(self) -> int:
        """``max_completion_length``, or the budget derived from turns, K and renders."""
        if self.max_completion_length is not None:
            return self.max_completion_length
        if not self.tools:
            return self.max_turn_tokens
        render_tokens = math.ceil(self.render_size / 32) ** 2 + 40
        # A text tool's sentence is about 60 tokens.
        calls = self.max_renders + self.text_tool_calls
        return (
            (calls + 1) * self.max_turn_tokens
            + self.max_renders * render_tokens
            + self.text_tool_calls * 80
        )

    def batch_plan(self, num_processes: int, num_rows: int) -> BatchPlan:
        """The per-device batch and the step counts for ``num_processes`` processes."""
        if num_processes < 1 or self.global_batch_size % num_processes:
            raise InvalidInputError(
                f"global_batch_size {self.global_batch_size} cannot be split over "
                f"{num_processes} processes; use a multiple of {num_processes}"
            )
        completions = self.global_batch_size * self.gradient_accumulation_steps
        prompts = completions // self.num_generations
        per_epoch = math.ceil(num_rows / prompts) if num_rows else 0
        total = (
            self.max_steps if self.max_steps > 0 else math.ceil(per_epoch * self.num_train_epochs)
        )
        return BatchPlan(
            num_processes=num_processes,
            per_device_batch=self.global_batch_size // num_processes,
            completions_per_step=completions,
            prompts_per_step=prompts,
            steps_per_epoch=per_epoch,
            total_steps=total,
        )

    def grpo_arguments(self, num_processes: int = 1) -> dict[str, Any]:
        """Keyword arguments for ``trl.GRPOConfig`` on ``num_processes`` processes."""
        per_device = self.batch_plan(num_processes, 0).per_device_batch
        # Per model turn, as the authors capped each round; vLLM and transformers name the cap
        # differently, and max_completion_length alone would let one turn eat the budget.
        turn_cap = {"max_tokens" if self.use_vllm else "max_new_tokens": self.max_turn_tokens}
        extra = dict(self.extra)
        generation = {**turn_cap, **(extra.pop("generation_kwargs", None) or {})}
        return {
            "output_dir": self.output_dir,
            "num_generations": self.num_generations,
            "per_device_train_batch_size": per_device,
            "gradient_accumulation_steps": self.gradient_accumulation_steps,
            "learning_rate": self.learning_rate,
            "lr_scheduler_type": self.lr_scheduler_type,
            # transformers 5 reads a float in [0, 1) as the warm-up share of all steps.
            "warmup_steps": float(self.warmup_ratio),
            "num_train_epochs": self.num_train_epochs,
            "max_completion_length": self.completion_budget,
            "generation_kwargs": generation,
            "temperature": self.temperature,
            "repetition_penalty": self.repetition_penalty,
            "loss_type": self.loss_type,
            "beta": self.beta,
            "epsilon": self.epsilon,
            "max_grad_norm": self.max_grad_norm,
            "weight_decay": self.weight_decay,
            "reward_weights": [1.0, self.format_weight],  # R = R_ans + λ_fmt R_fmt
            # K renders, plus one call past the budget that the environment refuses, so the
            # model learns the refusal rather than being cut off mid-call.
            "max_tool_calling_iterations": self.max_renders + self.text_tool_calls + 1,
            "use_vllm": self.use_vllm,
            "vllm_mode": self.vllm_mode,
            "bf16": self.bf16,
            "max_steps": self.max_steps,
            "seed": self.seed,
            "logging_steps": self.logging_steps,
            "report_to": [],  # no wandb/tensorboard unless asked for (extra: report_to)
            # Smoke runs (a few steps) write no multi-GB checkpoints.
            "save_strategy": "no" if self.max_steps > 0 and self.max_steps < 50 else "steps",
            **extra,
        }


def _check_types(config: RLConfig) -> None:
    """Every setting has its declared type (YAML gives ``'3'`` or ``eight`` as easily as 3)."""
    hints = typing.get_type_hints(RLConfig)
    for spec in dataclasses.fields(RLConfig):
        value = getattr(config, spec.name)
        hint = hints[spec.name]
        union = typing.get_origin(hint) in (typing.Union, types.UnionType)
        allowed = typing.get_args(hint) if union else (hint,)
        if value is None and type(None) in allowed:
            continue
        if typing.get_origin(hint) is typing.Literal:
            if value not in typing.get_args(hint):
                choices = ", ".join(repr(choice) for choice in typing.get_args(hint))
                raise InvalidInputError(f"{spec.name}: {echo(value)}; use one of {choices}")
            continue
        if isinstance(value, bool) and bool not in allowed:
            ok = False  # True is an int to Python, not to a config
        elif float in allowed and isinstance(value, int | float):
            ok = math.isfinite(value)
        else:
            ok = any(
                isinstance(value, typing.get_origin(kind) or kind)
                for kind in allowed
                if kind is not type(None)
            )
        if not ok:
            kinds = " or ".join(getattr(k, "__name__", str(k)) for k in allowed)
            raise InvalidInputError(f"{spec.name}: expected {kinds}, got {echo(value)}")


def load_config(path: str | os.PathLike[str] | None = None, **overrides: Any) -> RLConfig:
    """Read a YAML config (unknown keys are an error naming them); overrides win."""
    values: dict[str, Any] = {}
    if path is not None:
        import yaml

        try:
            text = Path(path).read_text(encoding="utf-8")
            values = yaml.safe_load(text) or {}
        except UnicodeDecodeError as exc:
            raise InvalidInputError(f"{path}: not UTF-8 text (byte {exc.start})") from None
        except yaml.YAMLError as exc:  # syntax, tabs, and tags like !!python/object
            where = getattr(exc, "problem_mark", None)
            line = f" at line {where.line + 1}" if where is not None else ""
            problem = getattr(exc, "problem", None) or type(exc).__name__
            raise InvalidInputError(f"{path}: not valid YAML{line} ({problem})") from None
        if not isinstance(values, dict):
            raise InvalidInputError(f"{path}: expected a mapping of settings")
        if not all(isinstance(key, str) for key in values):
            raise InvalidInputError(f"{path}: every setting's name must be text")
    values.update({k: v for k, v in overrides.items() if v is not None})
    known = {f.name for f in dataclasses.fields(RLConfig)}
    if "views" in values:
        raise InvalidInputError(
            f"{path or 'config'}: 'views' is now 'view_preset' (ours or paper); rename the key"
        )
    if "per_device_train_batch_size" in values:
        raise InvalidInputError(
            f"{path or 'config'}: per_device_train_batch_size is derived now; set "
            "global_batch_size (completions per micro-step over all processes, the paper's 8)"
        )
    unknown = sorted(set(values) - known)
    if unknown:
        raise InvalidInputError(
            f"{path or 'config'}: unknown setting(s) {', '.join(unknown)}; GRPOConfig fields go "
            "under 'extra:'"
        )
    return RLConfig(**values)
