"""A run_python cell in the viewer's panel is code, shown as text."""

import json

import pytest

pytest.importorskip("viser")

from think3d.viz.viewer import _call_line


def test_a_cell_is_shown_as_code_and_never_as_html():
    code = "x = 1 < 2\nprint('<img src=http://127.0.0.1:9/x>')"
    line = _call_line("run_python", json.dumps({"code": code}))
    escaped = "x = 1 &lt; 2\nprint(&#x27;&lt;img src=http://127.0.0.1:9/x&gt;&#x27;)"
    assert f"<pre><code>{escaped}" in line
    assert "<img" not in line
    other = _call_line("locate", '{"camera": 1, "x": "<b>"}')
    assert "<b>" not in other and other.startswith("\n  → locate(")
