"""Bodies of ``<tag>...</tag>`` blocks in model text, in linear time.

A block is a closing tag and the nearest opening tag before it: on well-formed text this is
``re.findall(r"<tag>(.*?)</tag>")``, but openings that were never closed do not swallow the
block that follows them (20,000 unclosed ``<tool_call>`` tags before a real call leave the real
call's body, not 20,000 tags and the call). A regex would also restart its lazy scan at every
opening tag, so a reply of many unclosed tags costs quadratic time (a 220,000-character reply
took 43 s); here openings and closings are found once each and paired in one pass.
"""

from __future__ import annotations

import bisect
import re

__all__ = ["tag_bodies"]


def tag_bodies(text: str, tag: str, *, ignore_case: bool = False) -> list[str]:
    """The stripped body of each ``<tag>…</tag>`` block, in order: each closing tag ends the
    block opened by the last opening tag before it (and after the previous block)."""
    flags = re.IGNORECASE if ignore_case else 0
    opening = re.compile(rf"<{re.escape(tag)}>", flags)
    closing = re.compile(rf"</{re.escape(tag)}>", flags)
    opened_at = [m.end() for m in opening.finditer(text)]  # where each body would start
    bodies = []
    position = 0
    for close in closing.finditer(text):
        index = bisect.bisect_right(opened_at, close.start()) - 1
        if index < 0 or opened_at[index] < position:
            continue  # no opening since the previous block: a stray closing tag
        bodies.append(text[opened_at[index] : close.start()].strip())
        position = close.end()
    return bodies
