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
* else, for a multiple-choice answer, the letter the episode read (a full-width ``Ｂ``, a
  letter between zero-width spaces and the option's own text read as its letter; the options
  a question lists are the task's options); for a phrase, the body of the final ``<answer>``
  tag; else the final text (nothing was recognised as an answer).

``--reply full`` sends the whole final text. The trajectory, the ``think3d`` field and the
header keep everything either way. The harness's instruction itself stays in the question the
backend model reads (the request's text is the question, verbatim); only the format of the
served content follows it.
"""

from __future__ import annotations

import re
from typing import Literal, get_args

from think3d.agent.episode import Episode
from think3d.answers import answer_blocks, normalized

__all__ = ["REPLY_MODES", "AnswerForm", "ReplyMode", "requested_form", "served_content"]

ReplyMode = Literal["answer", "full"]
REPLY_MODES: tuple[ReplyMode, ...] = get_args(ReplyMode)
AnswerForm = Literal["letter", "parenthesized", "phrase"]

# The instructions harnesses write, as they write them (lmms-eval's BLINK pre-prompt and
# VSI-Bench post-prompts, VLMEvalKit's and MindCube's), matched case-insensitively. Every run
# is bounded ({0,12} letters after "answer", {1,8} spaces): the request's text is anyone's,
# and an unbounded run after a word that repeats (a 120 kB question without spaces) makes a
# regex scan quadratic.
_VERB = r"(?:answer|respond|reply)\w{0,12}"
_SPACE = r"\s{1,8}"
_GAP = r"\s{0,8}"
_PARENTHESIZED = re.compile(
    rf"{_VERB}\b[^.\n]{{0,40}}?\({_GAP}[A-Z]{_GAP}\)(?:{_GAP}(?:,|or){_GAP}\({_GAP}[A-Z]{_GAP}\))+",
    re.IGNORECASE,
)
_LETTER = re.compile(
    rf"{_VERB}{_SPACE}(?:only{_SPACE})?with{_SPACE}(?:the{_SPACE}|a{_SPACE}|one{_SPACE})?"
    rf"(?:option'?s?{_SPACE}|choice'?s?{_SPACE}|correct{_SPACE})?letter"
    rf"|{_VERB}{_SPACE}with{_SPACE}[A-Z](?:{_GAP},{_GAP}[A-Z]){{0,25}}"
    rf"(?:,?{_GAP}(?:or|and){_GAP}[A-Z])?{_SPACE}without"
    rf"|(?:only|just){_SPACE}(?:give|output|return|provide){_SPACE}the{_SPACE}(?:option{_SPACE})?letter",
    re.IGNORECASE,
)
_PHRASE = re.compile(
    rf"single{_SPACE}word{_SPACE}or{_SPACE}phrase|(?:answer|respond)\w{{0,12}}{_SPACE}with{_SPACE}"
    rf"(?:a|one){_SPACE}(?:single{_SPACE})?(?:number|numerical{_SPACE}value|integer|word)",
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
    form = requested_form(episode.task.question)
    if choice is not None and form != "phrase":
        # The letter the episode read (a full-width "Ｂ", "B" between zero-width spaces or the
        # option's text all read as B), in the asked form: what the harness compares.
        return f"({choice})" if form == "parenthesized" else choice
    blocks = [block for block in (normalized(b).strip() for b in answer_blocks(final)) if block]
    if blocks:
        return blocks[-1]
    if choice is not None:
        return choice
    return final
