"""Think3D-RL settings: one YAML file; the defaults are the paper's.

Token budget: in TRL a tool result (its text *and* its image tokens) is part of the
completion and counts towards ``max_completion_length``; a result that would overflow it is
dropped. A Qwen3-VL render of ``render_size`` 336 px costs (336 / 16)² / 4 ≈ 110 image tokens;
K = 3 renders with their calls and captions take about 500 tokens, which leaves about 1,000
for reasoning and the answer within the default 1,536 (the paper's 1,024 fits K = 3 only with
short reasoning or smaller renders).
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from think3d.errors import InvalidInputError

__all__ = ["RLConfig", "load_config"]


@dataclass(frozen=True)
class RLConfig:
    """The training run.

    Args:
        model: hub id or folder of the policy (Qwen3-VL-4B-Instruct in the paper).
        data: the JSONL written by ``think3d rl build-data``.
        output_dir: checkpoints, logs and the reward curves.
        tools: ``False`` is the "standard GRPO" baseline (same data, no tool).
        max_renders: the budget K.
        render_size: long side of renders in pixels.
        num_generations: rollouts per prompt (GRPO group size).
        per_device_train_batch_size, gradient_accumulation_steps: the batch.
        learning_rate, lr_scheduler_type, warmup_ratio, num_train_epochs: the schedule.
        max_completion_length: TRL's completion budget, tool results included.
        loss_type, beta: TRL's GRPO loss variant and KL coefficient, stated explicitly.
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
    render_size: int = 336
    num_generations: int = 8
    per_device_train_batch_size: int = 8
    gradient_accumulation_steps: int = 4
    learning_rate: float = 1e-6
    lr_scheduler_type: str = "cosine"
    warmup_ratio: float = 0.05
    num_train_epochs: float = 1.0
    max_completion_length: int = 1536
    loss_type: str = "grpo"
    beta: float = 0.0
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
        if self.per_device_train_batch_size % self.num_generations and not self.extra.get(
            "generation_batch_size"
        ):
            raise InvalidInputError(
                f"per_device_train_batch_size ({self.per_device_train_batch_size}) must be a "
                f"multiple of num_generations ({self.num_generations}); set both, e.g. 8 and 8"
            )
        if self.max_renders < 0:
            raise InvalidInputError("max_renders: must be ≥ 0")

    def grpo_arguments(self) -> dict[str, Any]:
        """Keyword arguments for ``trl.GRPOConfig``."""
        return {
            "output_dir": self.output_dir,
            "num_generations": self.num_generations,
            "per_device_train_batch_size": self.per_device_train_batch_size,
            "gradient_accumulation_steps": self.gradient_accumulation_steps,
            "learning_rate": self.learning_rate,
            "lr_scheduler_type": self.lr_scheduler_type,
            # transformers 5 reads a float in [0, 1) as the warm-up share of all steps.
            "warmup_steps": float(self.warmup_ratio),
            "num_train_epochs": self.num_train_epochs,
            "max_completion_length": self.max_completion_length,
            "loss_type": self.loss_type,
            "beta": self.beta,
            "reward_weights": [1.0, self.format_weight],
            "max_tool_calling_iterations": self.max_renders + 1,
            "use_vllm": self.use_vllm,
            "vllm_mode": self.vllm_mode,
            "bf16": self.bf16,
            "max_steps": self.max_steps,
            "seed": self.seed,
            "logging_steps": self.logging_steps,
            "report_to": [],
            "save_strategy": "no" if self.max_steps > 0 and self.max_steps < 50 else "steps",
            **self.extra,
        }


def load_config(path: str | os.PathLike[str] | None = None, **overrides: Any) -> RLConfig:
    """Read a YAML config (unknown keys are an error naming them); overrides win."""
    values: dict[str, Any] = {}
    if path is not None:
        import yaml

        text = Path(path).read_text(encoding="utf-8")
        values = yaml.safe_load(text) or {}
        if not isinstance(values, dict):
            raise InvalidInputError(f"{path}: expected a mapping of settings")
    values.update({k: v for k, v in overrides.items() if v is not None})
    known = {f.name for f in dataclasses.fields(RLConfig)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise InvalidInputError(
            f"{path or 'config'}: unknown setting(s) {', '.join(unknown)}; GRPOConfig fields go "
            "under 'extra:'"
        )
    return RLConfig(**values)
