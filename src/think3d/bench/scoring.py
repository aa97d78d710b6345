r"""Scoring: the strict ``<answer>`` letter first, then the benchmark's official extractor.

Unparsed answers are wrong and counted. Every prediction records *how* it was read
(``ScoredAnswer.method``), and reports count the methods apart:

* ``tag`` / ``tag_multiple``: ours, strict: the letter inside ``<answer>…</answer>`` (the format
  Think3D asks for; :func:`think3d.answers.parse_choice`).
* ``official``: the benchmark's own extractor, applied to the whole reply, with its quirks:

  - MindCube (``extract_answer`` of the MindCube repository's evaluation code): the *last*
    case-sensitive ``([A-E])\.`` anywhere (no word boundary, so "next to the DVD. My answer is
    B" reads D and "the answer is b." reads nothing), then its ``<Answer>``-section patterns,
    its priority patterns and its line-by-line fallbacks, in that order;
  - BLINK: an exact ``A``/``(A)`` reply, else the single ``(X)`` option token among the
    whitespace-separated words of the last paragraph, then of the whole reply;
  - VSI-Bench (``fuzzy_matching`` + ``exact_match`` of its lmms-eval task): the reply split on
    single spaces, the first piece with trailing periods stripped and then whitespace, equal to
    the answer ignoring case (so "(B)", "**B**" and "B\nThe chair…" read nothing).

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
from think3d.answers import parse_choice
from think3d.errors import InvalidInputError
from think3d.limits import echo

__all__ = [
    "BLINK_CHANCE_ALWAYS_B",
    "ScoredAnswer",
    "accuracy",
    "blink_extract",
    "extract_answer",
    "mean_relative_accuracy",
    "mean_std",
    "mindcube_extract",
    "normalize_options",
    "score_answer",
    "vsi_extract",
]

BLINK_CHANCE_ALWAYS_B = 74 / 133  # 55.64 %: answering (B) everywhere on the val split


@dataclass(frozen=True)
class ScoredAnswer:
    prediction: str | None
    method: str
    correct: bool


# MindCube's official cascade, pattern for pattern (its order is its behaviour).
_MC_SIMPLE = re.compile(r"([A-E])\.")
_MC_ANSWER_SECTION = re.compile(r"<Answer>(.*?)(?:<|$)", re.DOTALL)
_MC_SECTION_PATTERNS = [
    re.compile(p)
    for p in (
        r"[Mm]y answer is ([A-E])",
        r"[Mm]y answer is ([A-E])\.",
        r"[Tt]he answer is ([A-E])",
        r"(?:Answer: )?([A-E])\.",
        r"\b([A-E])\b",
    )
]
_MC_PRIORITY_PATTERNS = [
    re.compile(p)
    for p in (
        r"(?:Answer: )?([A-E])\. [A-Za-z0-9 \-\(\)\'\",]+(?=(?:\n|$|\.|\"))",
        r"(?:Answer: )?([A-E])\. [A-Za-z0-9 \-\(\)\'\"]+",
        r"(?:^|\n)(?:Answer: )?([A-E])(?:\.|$|\s)",
        r"[\*\"]([A-E])[\*\"]",
        r"\bAnswer:?\s*([A-E])\b",
        r"[Mm]y answer is ([A-E])",
        r"[Mm]y answer is ([A-E])\.",
        r"answer is ([A-E])",
    )
]
_MC_LINE_FULL = re.compile(r"([A-E])\. [A-Za-z0-9 \-\(\)\'\",]+")
_MC_LINE_LETTER = re.compile(r"\b([A-E])\b")


def mindcube_extract(text: str, letters: Sequence[str] = "ABCDE") -> str | None:
    """MindCube's official extractor (``letters`` is unused: the official code reads A–E).

    Examples:
        >>> mindcube_extract("next to the DVD. My answer is B")
        'D'
        >>> mindcube_extract("the answer is b.") is None
        True
    """
    del letters  # the official rule knows only A-E
    if not text:
        return None
    simple = _MC_SIMPLE.findall(text)
    if simple:
        return simple[-1]
    section = _MC_ANSWER_SECTION.search(text)
    if section:
        for pattern in _MC_SECTION_PATTERNS:
            found = pattern.findall(section.group(1))
            if found:
                return found[-1]
    for pattern in _MC_PRIORITY_PATTERNS:
        found = pattern.findall(text)
        if found:
            return found[-1]
    lines = text.split("\n")
    full = [match.group(1) for line in lines if (match := _MC_LINE_FULL.search(line))]
    if full:
        return full[-1]
    for line in reversed(lines):
        match = _MC_LINE_LETTER.search(line)
        if match:
            return match.group(1)
    return None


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
    """VSI-Bench's official reading: ``text.split(' ')[0].rstrip('.').strip()``, matched to an
    option letter ignoring case (its ``exact_match`` lowercases both sides).

    Examples:
        >>> vsi_extract("B. The chair", "ABCD")
        'B'
        >>> vsi_extract("**B**", "ABCD") is None
        True
    """
    word = text.split(" ")[0].rstrip(".").strip()
    matches = [letter for letter in letters if letter.lower() == word.lower()]
    return matches[0] if matches else None


_OFFICIAL = {"mindcube": mindcube_extract, "blink": blink_extract, "vsibench": vsi_extract}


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
        texts = [str(t) for t in value]
        letters = [chr(ord("A") + k) for k in range(len(texts))]
        prefixed = [
            re.match(rf"^\(?{letter}[.)]\s*(.*)$", t, re.DOTALL)
            for letter, t in zip(letters, texts, strict=True)
        ]
        if texts and all(prefixed):
            return {
                letter: m.group(1).strip() for letter, m in zip(letters, prefixed, strict=True) if m
            }
        return dict(zip(letters, texts, strict=True))
    raise InvalidInputError(
        f"options: expected a list of option texts or an object letter → text, got "
        f"{type(value).__name__}"
    )


def extract_answer(
    text: str | None,
    benchmark: str,
    options: Mapping[str, str] | Sequence[str],
    *,
    tag_first: bool = True,
    lenient: bool | None = None,
) -> tuple[str | None, str]:
    """The predicted letter and how it was found (see the module docstring).

    Args:
        text: the model's reply.
        benchmark: ``mindcube``, ``blink`` or ``vsibench``.
        options: letter → text, or the letters.
        tag_first: read a strict ``<answer>`` tag before the official extractor (``False``:
            the official extractor alone, exactly as the benchmark's code scores).
        lenient: after the official extractor, try our lenient fallbacks (``lenient_*``);
            default on for BLINK only (in place of its official LLM step).
    """
    if benchmark not in _OFFICIAL:
        raise InvalidInputError(f"benchmark: {echo(benchmark)}; use one of {', '.join(_OFFICIAL)}")
    text = text or ""
    letters = [k.upper() for k in options] or list("ABCDEF")
    parsed = parse_choice(text, options if options else letters)
    if tag_first and parsed.method in ("tag", "tag_multiple") and parsed.choice is not None:
        return parsed.choice, parsed.method
    official = _OFFICIAL[benchmark](text, letters)
    if official is not None:
        return official, "official"
    use_lenient = benchmark == "blink" if lenient is None else lenient
    if use_lenient and parsed.choice is not None and parsed.method not in ("tag", "tag_multiple"):
        return parsed.choice, f"lenient_{parsed.method}"
    return None, "none"


def score_answer(
    text: str | None,
    answer: str,
    benchmark: str,
    options: Mapping[str, str] | Sequence[str],
    *,
    tag_first: bool = True,
    lenient: bool | None = None,
) -> ScoredAnswer:
    prediction, method = extract_answer(
        text, benchmark, options, tag_first=tag_first, lenient=lenient
    )
    truth = answer.strip().strip("().").upper()
    return ScoredAnswer(prediction, method, prediction is not None and prediction == truth)


def mean_relative_accuracy(prediction: float | None, truth: float) -> float:
    """VSI-Bench MRA; ``None`` or a non-number scores 0."""
    if prediction is None or not math.isfinite(prediction) or truth == 0:
        return float(prediction == truth)
    error = abs(prediction - truth) / abs(truth)
    # The official thresholds (built with numpy.linspace, float rounding included) and its "≤".
    thresholds = np.linspace(0.5, 0.95, int((0.95 - 0.5) / 0.05 + 2))
    return float(np.mean(error <= 1 - thresholds))


def accuracy(values: Iterable[bool]) -> float:
    values = list(values)
    return 100.0 * sum(values) / len(values) if values else float("nan")


def mean_std(values: Sequence[float]) -> tuple[float, float]:
    """Mean and sample standard deviation (0 for a single run)."""
    if not values:
        return float("nan"), float("nan")
    return statistics.fmean(values), statistics.stdev(values) if len(values) > 1 else 0.0
