"""Answer parsing: one module for the agent loop, the benchmark scorers and the RL rewards.

The contract asks models to answer inside ``<answer>…</answer>``. :func:`parse_choice` reads a
multiple-choice letter strictly from that tag first and records *how* it found the answer, so
that strict consumers (RL rewards) can insist on the tag while lenient ones (evaluation of
models that ignore the format) fall back to documented heuristics:

1. ``tag``: exactly one ``<answer>`` block (tag names case-insensitive) holding one option
   letter, in any of the forms ``B``, ``(B)``, ``B.``, ``B) text`` or the option's own text.
2. ``tag_multiple``: several blocks; the last one counts.
3. ``bare``: the whole reply is a letter (``B``, ``(B)``, ``B.``).
4. ``phrase``: the last "answer/option/choice is X" phrase.
5. ``option_token``: exactly one distinct ``(X)`` token among the reply's words (BLINK's rule).
6. ``option_text``: exactly one option's text appears as a whole word or phrase, in the
   first sentence, else the last one (models lead or close with their conclusion), else
   anywhere in the reply.
7. ``none``: nothing found; scorers count it as wrong.

Replies and option texts are read in Unicode's compatibility form (NFKC: a full-width ``Ｂ``
is ``B``) without invisible format characters (zero-width spaces and joiners, a byte-order
mark): what a reader sees as the letter B is B (:func:`normalized`).

:func:`read_answer` is the one reader of a final reply: the agent loop records its result as
the episode's answer and evaluation scores that same result. Without a benchmark it is
:func:`parse_choice`; with one it reads the strict tag first, then the benchmark's official
extractor (:mod:`think3d.extractors`), then (BLINK by default) our fallbacks as
``lenient_<rule>``.
"""

from __future__ import annotations

import re
import unicodedata
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Literal, get_args

from think3d._tags import tag_bodies
from think3d.errors import InvalidInputError
from think3d.extractors import OFFICIAL_EXTRACTORS, blink_extract, blink_relaxed
from think3d.limits import echo

__all__ = [
    "DEFAULT_LETTERS",
    "OFFICIAL_READERS",
    "PARSE_METHODS",
    "OfficialReader",
    "ParseMethod",
    "ParsedChoice",
    "answer_blocks",
    "lettered",
    "listed_options",
    "normalized",
    "offered_letters",
    "parse_choice",
    "parse_inline_options",
    "read_answer",
    "register_reader",
]

DEFAULT_LETTERS: tuple[str, ...] = ("A", "B", "C", "D", "E", "F")
"""The letters a question offers when its options are not known apart from its text: A–F, as
many as the longest option list of the benchmarks (VSI-Bench has up to 4, MindCube 5, BLINK 4)."""

ParseMethod = Literal[
    "tag",
    "tag_multiple",
    "bare",
    "phrase",
    "option_token",
    "option_text",
    "official",
    "lenient_blink",
    "lenient_bare",
    "lenient_phrase",
    "lenient_option_token",
    "lenient_option_text",
    "none",
]
"""How an answer was read: :func:`parse_choice`'s rules, and :func:`read_answer`'s
``official`` (the benchmark's extractor) and ``lenient_<rule>`` (our fallback after it)."""
PARSE_METHODS: tuple[ParseMethod, ...] = get_args(ParseMethod)


Extractor = Callable[[str, Sequence[str]], str | None]


@dataclass(frozen=True)
class OfficialReader:
    """How a benchmark's own code reads a reply: its ``extract`` ``(reply, letters) → letter
    or None`` (:mod:`think3d.extractors`), and, where the official code hands the replies it
    cannot read to an LLM, a ``relaxed`` reader in its place (method :attr:`relaxed_method`),
    on by default when ``lenient_by_default``."""

    extract: Extractor
    relaxed: Extractor | None = None
    relaxed_method: ParseMethod = "lenient_blink"
    lenient_by_default: bool = False


OFFICIAL_READERS: dict[str, OfficialReader] = {
    name: OfficialReader(extract) for name, extract in OFFICIAL_EXTRACTORS.items()
}
# BLINK's official code asks GPT-3.5 what its rule cannot read: our relaxed reader stands in.
OFFICIAL_READERS["blink"] = OfficialReader(blink_extract, blink_relaxed, "lenient_blink", True)
"""Every benchmark's reader by name: the built-in ones, and those :func:`register_reader` adds
(the benchmark registry, :mod:`think3d.bench.benchmarks`, registers each record's)."""


def register_reader(benchmark: str, reader: OfficialReader) -> None:
    """Let :func:`read_answer` read ``benchmark``'s answers with ``reader`` (its official
    code's rule), wherever the benchmark is named: the agent's episode and the scorer alike."""
    OFFICIAL_READERS[benchmark] = reader


# Keywords in any case, the letter in capitals only: "another option is a rotation" must not
# read as option A.
_PHRASE = re.compile(
    r"\b(?i:answer|option|choice)\s*(?i:is|would be|should be|:)?\s*[:\-]?\s*\**\s*"
    r"\(?([A-Z])\)?(?![A-Za-z])"
)


@dataclass(frozen=True)
class ParsedChoice:
    """The letter found (or ``None``) and how it was found."""

    choice: str | None
    method: ParseMethod

    @property
    def strict(self) -> bool:
        """Found in a single well-formed ``<answer>`` block."""
        return self.method == "tag"


def offered_letters(options: Mapping[str, str] | Sequence[str] = ()) -> tuple[str, ...]:
    """The letters a question offers: its options' letters, else :data:`DEFAULT_LETTERS`. The
    one rule of the agent loop, the scorers and the RL rewards.

    >>> offered_letters({"A": "left", "B": "right"})
    ('A', 'B')
    >>> offered_letters([])
    ('A', 'B', 'C', 'D', 'E', 'F')
    """
    return tuple(letter.upper() for letter in options) or DEFAULT_LETTERS


def lettered(texts: Sequence[str]) -> dict[str, str]:
    """Option texts in order as letter → text, lettered A, B, C, ...

    >>> lettered(["left", "right"])
    {'A': 'left', 'B': 'right'}
    """
    if len(texts) > 26:
        raise InvalidInputError(f"options: at most 26 can be lettered, got {len(texts)}")
    return {chr(ord("A") + k): text for k, text in enumerate(texts)}


def normalized(text: str) -> str:
    """``text`` as answers are read: NFKC, invisible format characters (Unicode category Cf:
    zero-width spaces, joiners, the byte-order mark) removed.

    >>> normalized("\\u200bＢ\\u200b")
    'B'
    """
    if text.isascii():
        return text
    text = unicodedata.normalize("NFKC", text)
    return "".join(c for c in text if unicodedata.category(c) != "Cf")


_OPTION = re.compile(r"(?:(?<=\s)|^)\(?([A-H])[.)]\s+")


def parse_inline_options(question: str) -> dict[str, str]:
    """Options written in the question (``A. left B. right`` or ``(A) left``), in order."""
    matches = list(_OPTION.finditer(question))
    letters = [m.group(1) for m in matches]
    expected = [chr(ord("A") + k) for k in range(len(letters))]
    if not matches or letters != expected:
        return {}
    options = {}
    for index, match in enumerate(matches):
        end = matches[index + 1].start() if index + 1 < len(matches) else len(question)
        options[match.group(1)] = question[match.end() : end].strip().rstrip(",;")
    return options


def listed_options(prompt: str) -> dict[str, str]:
    """The options a prompt lists (``(A) left`` / ``A. left``), read from its last lines: the
    :func:`parse_inline_options` of the longest tail of whole lines that lists A, B, … in order
    (an instruction line before the options may name letters too: "respond with A, B").

    Linear in the prompt: the option marks are found once, and a tail is valid when its marks
    run A, B, C, … to the end.

    >>> listed_options("Respond with A or B.\\n(A) left\\n(B) right")
    {'A': 'left', 'B': 'right'}
    """
    marks = list(_OPTION.finditer(prompt))
    if not marks:
        return {}
    # runs_to_end[i]: marks i, i+1, ... are consecutive letters up to the last mark.
    runs_to_end = [False] * len(marks)
    runs_to_end[-1] = True
    for i in range(len(marks) - 2, -1, -1):
        step = ord(marks[i + 1].group(1)) - ord(marks[i].group(1)) == 1
        runs_to_end[i] = step and runs_to_end[i + 1]
    first = 0
    line_start = 0
    while True:
        while first < len(marks) and marks[first].start() < line_start:
            first += 1
        if first == len(marks):
            return {}
        if marks[first].group(1) == "A" and runs_to_end[first]:
            return parse_inline_options(prompt[line_start:])
        newline = prompt.find("\n", line_start)
        if newline < 0:
            return {}
        line_start = newline + 1


def answer_blocks(text: str) -> list[str]:
    """The stripped contents of every ``<answer>…</answer>`` block, in order."""
    return tag_bodies(text or "", "answer", ignore_case=True)


def parse_choice(
    text: str | None, options: Mapping[str, str] | Sequence[str] = DEFAULT_LETTERS
) -> ParsedChoice:
    """Extract a multiple-choice letter from a model's reply.

    Args:
        text: the reply.
        options: the letters, or a mapping letter → option text (enables ``option_text`` and
            letter-free answers inside the tag).

    Examples:
        >>> parse_choice("I think... <answer>(B)</answer>").choice
        'B'
        >>> parse_choice("The answer is C.").method
        'phrase'
    """
    texts = (
        {k: normalized(v) for k, v in options.items()}
        if isinstance(options, Mapping)
        else {k: "" for k in options}
    )
    letters = [letter.upper() for letter in texts]
    text = normalized(text or "")
    blocks = answer_blocks(text)
    if blocks:
        choice = _letter_in(blocks[-1], letters, texts)
        if choice is not None:
            return ParsedChoice(choice, "tag" if len(blocks) == 1 else "tag_multiple")
    stripped = text.strip().strip("*_ ").rstrip(".").strip("*_ ")
    bare = re.fullmatch(r"\(?([A-Za-z])\)?", stripped)
    if bare and bare.group(1).upper() in letters:
        return ParsedChoice(bare.group(1).upper(), "bare")
    phrases = [m.group(1).upper() for m in _PHRASE.finditer(text)]
    phrases = [p for p in phrases if p in letters]
    if phrases:
        return ParsedChoice(phrases[-1], "phrase")
    tokens = {m.upper() for m in re.findall(r"(?<!\S)\(([A-Za-z])\)(?=[\s.,:;!?]|$)", text)}
    tokens &= set(letters)
    if len(tokens) == 1:
        return ParsedChoice(tokens.pop(), "option_token")
    sentences = [part for part in re.split(r"(?<=[.!?])\s+|\n+", text.strip()) if part.strip()]
    for candidate in (*sentences[:1], *sentences[-1:], text):
        by_text = _by_option_text(candidate, texts)
        if by_text is not None:
            return ParsedChoice(by_text, "option_text")
    return ParsedChoice(None, "none")


def _letter_in(block: str, letters: Sequence[str], texts: Mapping[str, str]) -> str | None:
    """A letter answer inside a tag: ``B``, ``(B)``, ``B.``, ``B) left`` or the option text."""
    match = re.match(r"^\s*\(?([A-Za-z])\)?(?:[.):\s]|$)", block)
    if match and match.group(1).upper() in letters:
        return match.group(1).upper()
    return _by_option_text(block, texts, whole=True)


def _by_option_text(text: str, texts: Mapping[str, str], whole: bool = False) -> str | None:
    normalized = {
        letter.upper(): value.strip().lower() for letter, value in texts.items() if value.strip()
    }
    if not normalized:
        return None
    lowered = text.strip().lower().rstrip(".")
    if whole:
        hits = [letter for letter, value in normalized.items() if lowered == value]
    else:
        hits = [
            letter
            for letter, value in normalized.items()
            if re.search(rf"(?<![\w]){re.escape(value)}(?![\w])", lowered)
        ]
    return hits[0] if len(hits) == 1 else None


def read_answer(
    text: str | None,
    options: Mapping[str, str] | Sequence[str] = (),
    benchmark: str | OfficialReader | None = None,
    *,
    tag_first: bool = True,
    lenient: bool | None = None,
) -> ParsedChoice:
    """The answer of a final reply, read once for the episode and its score.

    Args:
        text: the model's reply.
        options: letter → text, or the letters (none: :data:`DEFAULT_LETTERS`).
        benchmark: ``mindcube``, ``blink`` or ``vsibench`` (or any benchmark's
            :class:`OfficialReader`): after a strict tag, read the way that benchmark's code
            reads (see :mod:`think3d.extractors`); ``None``: :func:`parse_choice` alone.
        tag_first: read a strict ``<answer>`` tag before the official extractor (``False``:
            the official extractor alone, exactly as the benchmark's code scores).
        lenient: after the official extractor, try our fallbacks (``lenient_*``); default on
            for BLINK only (in place of its official LLM step).

    Examples:
        >>> read_answer("<answer>B</answer>", "AB", "vsibench")
        ParsedChoice(choice='B', method='tag')
        >>> read_answer("B. The chair", "ABCD", "vsibench")
        ParsedChoice(choice='B', method='official')
    """
    letters = offered_letters(options)
    parsed = parse_choice(text, options or letters)
    if benchmark is None:
        return parsed
    reader = benchmark if isinstance(benchmark, OfficialReader) else None
    if reader is None:
        if benchmark not in OFFICIAL_READERS:
            raise InvalidInputError(
                f"benchmark: {echo(benchmark)}; use one of {', '.join(OFFICIAL_READERS)}"
            )
        reader = OFFICIAL_READERS[benchmark]
    if tag_first and parsed.method in ("tag", "tag_multiple") and parsed.choice is not None:
        return parsed
    official = reader.extract(text or "", letters)
    if official is not None:
        return ParsedChoice(official, "official")
    use_lenient = reader.lenient_by_default if lenient is None else lenient
    if use_lenient and reader.relaxed is not None:
        # Replies the official code hands to an LLM (BLINK: " A", "(A).") that say one letter.
        relaxed = reader.relaxed(text or "", letters)
        if relaxed is not None:
            return ParsedChoice(relaxed, reader.relaxed_method)
    if use_lenient and parsed.choice is not None and parsed.method in _LENIENT:
        return ParsedChoice(parsed.choice, _LENIENT[parsed.method])
    return ParsedChoice(None, "none")


_LENIENT: dict[ParseMethod, ParseMethod] = {
    "bare": "lenient_bare",
    "phrase": "lenient_phrase",
    "option_token": "lenient_option_token",
    "option_text": "lenient_option_text",
}
