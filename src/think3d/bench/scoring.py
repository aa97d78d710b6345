"""Scoring: the strict ``<answer>`` letter first, then the benchmark's official extractor.

Unparsed answers are wrong and counted. The official extractors, reimplemented:

* MindCube: the *last* ``X.`` anywhere in the text, else the last standalone letter (this
  misreads reasoning that mentions other options, which is why the tag comes first);
* BLINK: an exact ``A``/``(A)`` reply, else the single ``(X)`` option token among the
  whitespace-separated words of the last paragraph, then of the whole reply; the official
  last resort, asking an LLM to map the reply to an option, is replaced by the deterministic
  fallbacks of :func:`think3d.answers.parse_choice` (method ``lenient_<rule>``). On the real
  outputs in shared/data/blink this reproduces every official ``prediction`` (399 of 399,
  the three "(Z)" no-answers included);
* VSI-Bench: the first word of the reply, stripped of punctuation.

MRA (VSI's numeric metric): mean over θ ∈ {0.50, 0.55, …, 0.95} of 1[|ŷ − y| / y < 1 − θ].
"""

from __future__ import annotations

import re
import statistics
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from think3d.answers import answer_blocks, parse_choice

__all__ = [
    "BLINK_CHANCE_ALWAYS_B",
    "ScoredAnswer",
    "accuracy",
    "blink_extract",
    "extract_answer",
    "mean_relative_accuracy",
    "mean_std",
    "mindcube_extract",
    "score_answer",
    "vsi_extract",
]

BLINK_CHANCE_ALWAYS_B = 74 / 133  # 55.64 %: answering (B) everywhere on the val split


@dataclass(frozen=True)
class ScoredAnswer:
    prediction: str | None
    method: str
    correct: bool


def mindcube_extract(text: str, letters: Sequence[str]) -> str | None:
    found = [m.upper() for m in re.findall(r"\b([A-Za-z])\.", text) if m.upper() in letters]
    if found:
        return found[-1]
    alone = [m for m in re.findall(r"\b([A-Z])\b", text) if m in letters]
    return alone[-1] if alone else None


def blink_extract(text: str, letters: Sequence[str]) -> str | None:
    stripped = text.strip()
    exact = re.fullmatch(r"\(?([A-Z])\)?", stripped)
    if exact and exact.group(1) in letters:
        return exact.group(1)
    paragraphs = [p for p in re.split(r"\n\s*\n", stripped) if p.strip()]
    for chunk in ([paragraphs[-1]] if paragraphs else []) + [stripped]:
        tokens = {t[1] for t in chunk.split() if re.fullmatch(r"\([A-Z]\)[.,:;]?", t)}
        tokens &= set(letters)
        if len(tokens) == 1:
            return tokens.pop()
    return None


def vsi_extract(text: str, letters: Sequence[str]) -> str | None:
    words = text.strip().split()
    if not words:
        return None
    first = words[0].strip(".,:;()*").upper()
    return first if first in letters else None


_OFFICIAL = {"mindcube": mindcube_extract, "blink": blink_extract, "vsibench": vsi_extract}


def extract_answer(
    text: str | None, benchmark: str, options: Mapping[str, str] | Sequence[str]
) -> tuple[str | None, str]:
    """The predicted letter and how it was found: ``tag`` / ``tag_multiple`` (ours, strict)
    or ``official`` (the benchmark's extractor), or ``(None, "none")``."""
    text = text or ""
    letters = [k.upper() for k in options] or list("ABCDEF")
    parsed = parse_choice(text, options if options else letters)
    if parsed.method in ("tag", "tag_multiple") and parsed.choice is not None:
        return parsed.choice, parsed.method
    if answer_blocks(text):  # a tag without a usable letter: read its content officially
        text = answer_blocks(text)[-1]
    official = _OFFICIAL[benchmark](text, letters)
    if official is not None:
        return official, "official"
    if benchmark == "blink" and parsed.choice is not None:  # in place of the official LLM step
        return parsed.choice, f"lenient_{parsed.method}"
    return None, "none"


def score_answer(
    text: str | None, answer: str, benchmark: str, options: Mapping[str, str] | Sequence[str]
) -> ScoredAnswer:
    prediction, method = extract_answer(text, benchmark, options)
    truth = answer.strip().strip("().").upper()
    return ScoredAnswer(prediction, method, prediction is not None and prediction == truth)


def mean_relative_accuracy(prediction: float | None, truth: float) -> float:
    """VSI-Bench MRA; ``None`` or a non-number scores 0."""
    if prediction is None or truth == 0:
        return float(prediction == truth)
    error = abs(prediction - truth) / abs(truth)
    thresholds = [0.50 + 0.05 * k for k in range(10)]
    return sum(error < 1 - theta for theta in thresholds) / len(thresholds)


def accuracy(values: Iterable[bool]) -> float:
    values = list(values)
    return 100.0 * sum(values) / len(values) if values else float("nan")


def mean_std(values: Sequence[float]) -> tuple[float, float]:
    """Mean and sample standard deviation (0 for a single run)."""
    if not values:
        return float("nan"), float("nan")
    return statistics.fmean(values), statistics.stdev(values) if len(values) > 1 else 0.0
