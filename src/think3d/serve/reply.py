"""What ``think3d serve`` sends as a reply's ``content``: the answer in the form a harness scores.

An episode ends with reasoning and ``<answer>B</answer>`` (our system prompt asks for it, so
that the answer is read the same way in every run). Harnesses read the reply differently:
lmms-eval's BLINK task takes the reply's *leading* letter, its VSI-Bench task the first word,
VLMEvalKit's exact matching a lone option letter; reasoning in front of the answer scores 0.
So with ``--reply answer`` (the default) the content is the episode's answer alone:

* in the form the request's own instruction asks for, when it asks for one
  (:func:`requested_form`): a bare letter ("Answer with the option's letter from the given
  choices directly", "respond with A, B"), a letter in parentheses ("answer with (A) or (B)"),
  or a short phrase or number ("using a single word or phrase", "a number");
* else the body of the final ``<answer>`` tag; else the letter the episode read; else the
  final text (nothing was recognised as an answer).

``--reply full`` sends the whole final text. The trajectory, the ``think3d`` field and the
header keep everything either way. The harness's instruction itself stays in the question the
backend model reads (the request's text is the question, verbatim); only the format of the
served content follows it.
"""

from __future__ import annotations

import re
from typing import Literal, get_args

from think3d.agent.episode import Episode
from think3d.answers import answer_blocks

__all__ = ["REPLY_MODES", "AnswerForm", "ReplyMode", "requested_form", "served_content"]

ReplyMode = Literal["answer", "full"]
REPLY_MODES: tuple[ReplyMode, ...] = get_args(ReplyMode)
AnswerForm = Literal["letter", "parenthesized", "phrase"]

# The instructions harnesses write, as they write them (lmms-eval's BLINK pre-prompt and
# VSI-Bench post-prompts, VLMEvalKit's and MindCube's), matched case-insensitively.
_PARENTHESIZED = re.compile(
    r"(?:answer|respond|reply)\w*\b[^.\n]{0,40}?\(\s*[A-Z]\s*\)(?:\s*(?:,|or)\s*\(\s*[A-Z]\s*\))+",
    re.IGNORECASE,
)
_LETTER = re.compile(
    r"(?:answer|respond|reply)\w*\s+(?:only\s+)?with\s+(?:the\s+|a\s+|one\s+)?"
    r"(?:option'?s?\s+|choice'?s?\s+|correct\s+)?letter"
    r"|(?:respond|answer|reply)\w*\s+with\s+[A-Z](?:\s*,\s*[A-Z])*(?:,?\s*(?:or|and)\s*[A-Z])?"
    r"\s+without"
    r"|(?:only|just)\s+(?:give|output|return|provide)\s+the\s+(?:option\s+)?letter",
    re.IGNORECASE,
)
_PHRASE = re.compile(
    r"single\s+word\s+or\s+phrase|(?:answer|respond)\w*\s+with\s+(?:a|one)\s+(?:single\s+)?"
    r"(?:number|numerical\s+value|integer|word)",
    re.IGNORECASE,
)


def requested_form(question: str) -> AnswerForm | None:
    """The answer form the request's instruction asks for, or ``None`` when it asks none.

    >>> requested_form("Answer with the option's letter from the given choices directly.")
    'letter'
    >>> requested_form("Note: You only need to respond with A, B without providing any ...")
    'letter'
    >>> requested_form("Please answer the question using a single word or phrase.")
    'phrase'
    >>> requested_form("Is the lamp left of the sofa? (A) left (B) right") is None
    True
    """
    if _PARENTHESIZED.search(question):
        return "parenthesized"
    if _LETTER.search(question):
        return "letter"
    if _PHRASE.search(question):
        return "phrase"
    return None


def served_content(episode: Episode, mode: ReplyMode = "answer") -> str:
    """The reply's ``content`` for a finished episode (see the module docstring)."""
    final = episode.final_text
    if mode == "full":
        return final
    choice = episode.answer.choice if episode.answer is not None else None
    blocks = [block.strip() for block in answer_blocks(final) if block.strip()]
    body = blocks[-1] if blocks else None
    form = requested_form(episode.task.question)
    if form == "letter" and choice is not None:
        return choice
    if form == "parenthesized" and choice is not None:
        return f"({choice})"
    if body is not None:
        return body
    if choice is not None and form != "phrase":
        return choice
    return final
