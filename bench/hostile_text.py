"""Reading tags in hostile model text: the linear tag reader against the lazy regex it replaced.

Run: ``.venv/bin/python bench/hostile_text.py``. A reply of many unclosed ``<tool_call>`` (or
``<answer>``) tags makes ``re.findall(r"<tag>(.*?)</tag>")`` restart its scan at every opening
tag: quadratic time. ``think3d._tags.tag_bodies`` finds openings and closings once each. Both
are timed here on the same texts, in the same run; the ratio is regex time / ours.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import re  # noqa: E402
import time  # noqa: E402

from think3d._tags import tag_bodies  # noqa: E402


def seconds(function, text: str) -> float:
    started = time.perf_counter()
    function(text)
    return time.perf_counter() - started


def main() -> None:
    regex = re.compile(r"<tool_call>\s*(.*?)\s*</tool_call>", re.DOTALL)
    print(f"{'reply':>34} {'chars':>9} {'regex s':>9} {'ours s':>9} {'ratio':>8}")
    for label, unit, count in (
        ("unclosed <tool_call> tags", "<tool_call>", 5_000),
        ("unclosed <tool_call> tags", "<tool_call>", 20_000),
        ("well-formed calls", '<tool_call>{"name": "render_view"}</tool_call> ', 20_000),
        ("plain prose", "the chair is left of the table. ", 20_000),
    ):
        text = unit * count
        assert tag_bodies(text, "tool_call") == [b for b in regex.findall(text)]
        theirs = seconds(regex.findall, text)
        ours = seconds(lambda t: tag_bodies(t, "tool_call"), text)
        print(
            f"{label:>34} {len(text):>9,} {theirs:>9.3f} {ours:>9.4f} "
            f"{theirs / max(ours, 1e-9):>7.1f}x"
        )


if __name__ == "__main__":
    main()
