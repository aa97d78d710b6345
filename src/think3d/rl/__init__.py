"""Think3D-RL: GRPO on TRL with the agent's own tool, outcome-only rewards, cached scenes."""

from think3d.rl.config import RLConfig, load_config
from think3d.rl.rewards import accuracy_reward, format_reward, total_reward, zero_view_penalty

__all__ = [
    "RLConfig",
    "accuracy_reward",
    "format_reward",
    "load_config",
    "total_reward",
    "zero_view_penalty",
]
