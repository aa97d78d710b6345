"""RL tests reuse the agent's demo-room fixture."""

from ..agent.conftest import room  # noqa: F401  (a fixture, registered by import)
