"""Bodies of ``<tag>...</tag>`` blocks in model text, in linear time.

``re.findall(r"<tag>(.*?)</tag>")`` is what this computes, but a regex restarts its lazy scan
at every opening tag, so a reply of many unclosed ``<tool_call>`` tags costs quadratic time
(a 220,000-character reply took 43 s). Here openings and closings are found once each and
paired in one pass.
"""

from __future__ import annotations

import bisect
import re

__all__ = ["tag_bodies"]


def tag_bodies(text: str, tag: str, *, ignore_case: bool = False) -> list[str]:
    """The stripped body of each ``<tag>…</tag>`` block, in order, like the lazy regex:
    each block ends at the first closing tag after its opening, and the next block starts
    after that."""
    flags = re.IGNORECASE if ignore_case else 0
    opening = re.compile(rf"<{re.escape(tag)}>", flags)
    closing = re.compile(rf"</{re.escape(tag)}>", flags)
    starts = [m.end() for m in opening.finditer(text)]
    ends = [(m.start(), m.end()) for m in closing.finditer(text)]
    ends_at = [start for start, _ in ends]
    bodies = []
    position = 0
    for start in starts:
        if start < position:
            continue  # inside a block already read
        index = bisect.bisect_left(ends_at, start)
        if index == len(ends):
            break  # no closing tag after this one, nor after any later opening
        close_start, close_end = ends[index]
        bodies.append(text[start:close_start].strip())
        position = close_end
    return bodies
