"""The examples in docstrings are true: every module that has some runs them here."""

from __future__ import annotations

import doctest
import importlib
from pathlib import Path

import pytest

import think3d

SOURCE = Path(think3d.__file__).parent
MODULES = sorted(
    "think3d." + ".".join(path.relative_to(SOURCE).with_suffix("").parts)
    for path in SOURCE.rglob("*.py")
    if ">>> " in path.read_text(encoding="utf-8")
)


def test_the_examples_are_found():
    assert {"think3d.answers", "think3d.rl.rewards", "think3d.bench.scoring"} <= set(MODULES)


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name: str):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0
