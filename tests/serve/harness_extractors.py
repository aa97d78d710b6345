"""The answer extractors of the harnesses that score ``think3d serve``, ported for the tests as
their sources (read, then written here) behave: lmms-eval 0.7's BLINK, VSI-Bench and MindCube
tasks, and VLMEvalKit's exact matching (``can_infer``: option letter, then option text)."""

from __future__ import annotations

import re
import string

from think3d.extractors import mindcube_extract


def lmms_blink(reply: str) -> str:
    """lmms-eval ``blink/utils.py``: the reply's *leading* letter (``A``, ``(B)``, ``C.``)."""
    match = re.match(r"[\(\s]*([A-Z])[\)\.\s]*", reply.strip(), flags=re.IGNORECASE)
    return match.group(1).upper() if match else ""


def lmms_vsi(reply: str) -> str:
    """lmms-eval ``vsibench/utils.py``: the first space-separated word, a final '.' removed
    (compared case-insensitively with the letter, or read as a number)."""
    return reply.split(" ")[0].rstrip(".").strip()


def lmms_mindcube(reply: str) -> str | None:
    """lmms-eval ``mindcube/utils.py``: MindCube's official cascade (the same function)."""
    return mindcube_extract(reply.strip())


def vlmevalkit_exact(reply: str, choices: dict[str, str]) -> str | None:
    """VLMEvalKit ``can_infer``: a lone option letter among the reply's tokens (punctuation
    made spaces; the letter within the last four tokens), else a lone option text in a short
    reply."""
    text = reply
    for char in ".()[],:;!*#{}":
        text = text.replace(char, " ")
    tokens = text.split()
    found = [letter for letter in choices if letter in tokens]
    if len(found) == 1 and found[0] in tokens[-4:]:
        return found[0]
    lower = reply.lower()
    if len(lower) > 2 * sum(len(str(v)) for v in choices.values()):
        return None
    texts = [
        letter
        for letter, value in choices.items()
        if re.search(rf"(?<![\w-]){re.escape(str(value).lower())}(?![\w-])", lower)
    ]
    assert all(letter in string.ascii_uppercase for letter in choices)
    return texts[0] if len(texts) == 1 else None
