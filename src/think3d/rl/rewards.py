"""Outcome-only rewards of Think3D-RL: pure functions of a finished rollout.

``R(τ) = R_ans + λ_fmt · R_fmt`` (paper §Think3D-RL), no intermediate rewards:

* :func:`accuracy_reward`: 1 if the *strictly* parsed ``<answer>`` letter (exactly one well-formed
  block) equals the ground truth, else 0;
* :func:`format_reward`: 1 if the final turn answers in the required format and every earlier
  assistant turn is a well-formed tool call, else 0;
* :func:`zero_view_penalty` (optional, off by default): −1 per render at azimuth 0 and
  elevation 0 (the anchor's own view, which adds nothing).

A rollout is the list of assistant turns' texts (tool calls written as ``<tool_call>`` JSON).
"""

from __future__ import annotations

from collections.abc import Sequence

from think3d._json import parse_json
from think3d._tags import tag_bodies
from think3d.answers import DEFAULT_LETTERS, answer_blocks, parse_choice

__all__ = ["accuracy_reward", "format_reward", "total_reward", "zero_view_penalty"]


def accuracy_reward(
    final_text: str, answer: str, letters: Sequence[str] = DEFAULT_LETTERS
) -> float:
    """1.0 when the single ``<answer>`` block holds the right letter.

    >>> accuracy_reward("I think so. <answer>B</answer>", "B")
    1.0
    >>> accuracy_reward("The answer is B.", "B")  # outside the tags: not strict
    0.0
    """
    parsed = parse_choice(final_text, list(letters))
    return float(parsed.strict and parsed.choice == answer.strip().strip("().").upper())


def _is_tool_call_turn(text: str) -> bool:
    calls = tag_bodies(text, "tool_call")
    if not calls:
        return False
    for body in calls:
        payload, problem = parse_json(body)
        if problem is not None:
            return False
        if (
            not isinstance(payload, dict)
            or not isinstance(payload.get("name"), str)
            or not (isinstance(payload.get("arguments"), dict))
        ):
            return False
    return not answer_blocks(text)


def format_reward(turns: Sequence[str], letters: Sequence[str] = DEFAULT_LETTERS) -> float:
    """1.0 when every turn but the last is a well-formed tool call and the last answers once.

    >>> format_reward(['<tool_call>{"name": "render_view", "arguments": {}}</tool_call>',
    ...                '<answer>A</answer>'])
    1.0
    >>> format_reward(["<answer>A</answer><answer>B</answer>"])  # two answers
    0.0
    """
    if not turns:
        return 0.0
    *calls, final = turns
    final_ok = parse_choice(final, list(letters)).strict and not tag_bodies(final, "tool_call")
    return float(final_ok and all(_is_tool_call_turn(turn) for turn in calls))


def zero_view_penalty(views: Sequence[dict[str, float]]) -> float:
    """−1 per render at (azimuth 0, elevation 0).

    >>> zero_view_penalty([{"azimuth": 0, "elevation": 0}, {"azimuth": 30, "elevation": 0}])
    -1.0
    """
    return -float(sum(1 for v in views if v.get("azimuth") == 0 and v.get("elevation") == 0))


def total_reward(
    turns: Sequence[str],
    answer: str,
    *,
    format_weight: float = 1.0,
    views: Sequence[dict[str, float]] = (),
    zero_view_weight: float = 0.0,
    letters: Sequence[str] = DEFAULT_LETTERS,
) -> float:
    """``R_ans + λ_fmt R_fmt (+ optional zero-view penalty)`` for one rollout."""
    final = turns[-1] if turns else ""
    reward = accuracy_reward(final, answer, letters) + format_weight * format_reward(turns, letters)
    return reward + zero_view_weight * zero_view_penalty(views)
