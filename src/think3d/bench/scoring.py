r"""Scoring: the strict ``<answer>`` letter first, then the benchmark's official extractor.

Unparsed answers are wrong and counted. Every prediction records *how* it was read
(``ScoredAnswer.method``), and reports count the methods apart:

* ``tag`` / ``tag_multiple``: ours, strict: the letter inside ``<answer>…</answer>`` (the format
  Think3D asks for; :func:`think3d.answers.parse_choice`).
* ``official``: the benchmark's own extractor, applied to the whole reply, with its quirks
  (:mod:`think3d.extractors`: MindCube's case-sensitive cascade, BLINK's option-token rule,
  VSI-Bench's first word).

* ``lenient_<rule>``: ours, the documented fallbacks of :func:`~think3d.answers.parse_choice`
  (``bare``, ``phrase``, ``option_token``, ``option_text``). BLINK's official last resort asks an
  LLM to map a free-form reply to an option; we use these deterministic rules in its place (on
  the real outputs in shared/data/blink this reproduces all 399 official predictions), so they
  are on by default for BLINK only. ``lenient=True`` offers them for the other benchmarks.
* ``none``: nothing found (wrong).

MRA (VSI's numeric metric), as its code computes it: the mean over θ in
``numpy.linspace(0.50, 0.95, 10)`` of ``1[|ŷ − y| / y ≤ 1 − θ]``.
"""

from __future__ import annotations

import math
import re
import statistics
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from think3d._json import parse_json
from think3d.answers import ParsedChoice, lettered, read_answer
from think3d.errors import InvalidInputError
from think3d.limits import echo

__all__ = [
    "BLINK_CHANCE_ALWAYS_B",
    "ScoredAnswer",
    "accuracy",
    "is_correct",
    "mean_relative_accuracy",
    "mean_std",
    "normalize_options",
    "score_answer",
]

BLINK_CHANCE_ALWAYS_B = 74 / 133  # 55.64 %: answering (B) everywhere on the val split


@dataclass(frozen=True)
class ScoredAnswer:
    prediction: str | None
    method: str
    correct: bool


def normalize_options(value: object) -> dict[str, str]:
    """Options in any of the forms benchmark files hold them, as letter → text.

    A mapping is read as letter → text; a list (BLINK's ``choices``, VSI's ``["A. left", …]``)
    as the options in order, lettered A, B, C…; a JSON string as either; ``None`` or empty as
    no options. Anything else raises :class:`~think3d.errors.InvalidInputError`.

    Examples:
        >>> normalize_options(["left", "right"])
        {'A': 'left', 'B': 'right'}
        >>> normalize_options(["A. left", "B. right"])
        {'A': 'left', 'B': 'right'}
    """
    if value is None or value == "":
        return {}
    if isinstance(value, str):
        value, problem = parse_json(value)
        if problem is not None:
            raise InvalidInputError(
                f"options: neither a JSON list nor a JSON object ({problem})"
            ) from None
    if isinstance(value, Mapping):
        options = {}
        for letter, text in value.items():
            if not (isinstance(letter, str) and re.fullmatch(r"[A-Za-z]", letter.strip())):
                raise InvalidInputError(f"options: key {echo(letter)} is not an option letter")
            if not isinstance(text, str | int | float) or isinstance(text, bool):
                raise InvalidInputError(f"options: option {echo(letter)} is not text: {echo(text)}")
            options[letter.strip().upper()] = str(text)
        return options
    if isinstance(value, list | tuple):
        if len(value) > 26 or not all(
            isinstance(t, str | int | float) and not isinstance(t, bool) for t in value
        ):
            raise InvalidInputError("options: a list must hold at most 26 option texts")
        options = lettered([str(t) for t in value])
        # VSI writes its list as ["A. left", "B. right"]: when every entry carries its own
        # letter, in order, the letters are stripped from the texts.
        prefixed = {
            letter: re.match(rf"^\(?{letter}[.)]\s*(.*)$", text, re.DOTALL)
            for letter, text in options.items()
        }
        if options and all(prefixed.values()):
            return {letter: m.group(1).strip() for letter, m in prefixed.items() if m}
        return options
    raise InvalidInputError(
        f"options: expected a list of option texts or an object letter → text, got "
        f"{type(value).__name__}"
    )


def score_answer(
    text: str | None,
    answer: str,
    benchmark: str,
    options: Mapping[str, str] | Sequence[str],
    *,
    tag_first: bool = True,
    lenient: bool | None = None,
) -> ScoredAnswer:
    """Read ``text`` as :func:`~think3d.answers.read_answer` does for ``benchmark`` and compare
    it with the ground truth ``answer`` (what ``think3d score`` does to outputs from anywhere)."""
    parsed = read_answer(text, options, benchmark, tag_first=tag_first, lenient=lenient)
    return ScoredAnswer(parsed.choice, parsed.method, is_correct(parsed, answer))


def is_correct(parsed: ParsedChoice | None, answer: str) -> bool:
    """The letter read equals the ground truth (written ``B``, ``(B)`` or ``B.``)."""
    truth = answer.strip().strip("().").upper()
    return parsed is not None and parsed.choice is not None and parsed.choice == truth


def mean_relative_accuracy(prediction: float | None, truth: float) -> float:
    """VSI-Bench MRA; ``None`` or a non-number scores 0."""
    if prediction is None or not math.isfinite(prediction) or truth == 0:
        return float(prediction == truth)
    error = abs(prediction - truth) / abs(truth)
    # The official thresholds (built with numpy.linspace, float rounding included) and its "≤".
    thresholds = np.linspace(0.5, 0.95, int((0.95 - 0.5) / 0.05 + 2))
    return float(np.mean(error <= 1 - thresholds))


def accuracy(values: Iterable[float]) -> float:
    """Percent of ``values`` (bools, or expected scores in [0, 1]); NaN for none."""
    values = list(values)
    return 100.0 * sum(values) / len(values) if values else float("nan")


def mean_std(values: Sequence[float]) -> tuple[float, float]:
    """Mean and sample standard deviation (0 for a single run)."""
    if not values:
        return float("nan"), float("nan")
    return statistics.fmean(values), statistics.stdev(values) if len(values) > 1 else 0.0


def extract_answer(
    text: str | None,
    benchmark: str,
    options: Mapping[str, str] | Sequence[str],
    *,
    tag_first: bool = True,
    lenient: bool | None = None,
) -> tuple[str | None, str]:
    """Deprecated: :func:`~think3d.answers.read_answer` (which returns a ``ParsedChoice``);
    this returns its ``(choice, method)`` as the old function did."""
    from think3d._deprecation import warn_renamed

    warn_renamed("think3d.bench.scoring.extract_answer", "think3d.answers.read_answer")
    parsed = read_answer(text, options, benchmark, tag_first=tag_first, lenient=lenient)
    return parsed.choice, parsed.method
