"""The public API: names re-exported in sorted __all__, all importable, typed package."""

from __future__ import annotations

import importlib
from pathlib import Path

import pytest

import think3d

MODULES = [
    "think3d",
    "think3d.scene",
    "think3d.geometry",
    "think3d.render",
    "think3d.images",
    "think3d.errors",
    "think3d.synthetic",
    "think3d.threads",
    "think3d.viz",
    "think3d.answers",
    "think3d.recon",
    "think3d.recon.pi3",
    "think3d.agent",
    "think3d.agent.tool",
    "think3d.models",
    "think3d.bench",
    "think3d.bench.scoring",
    "think3d.rl",
    "think3d.rl.rewards",
]


@pytest.mark.parametrize("name", MODULES)
def test_all_is_sorted_and_importable(name: str):
    module = importlib.import_module(name)
    exported = list(module.__all__)
    # isort-style, as ruff's RUF022: CONSTANTS, then Classes, then functions.
    assert exported == sorted(exported, key=lambda n: (not n.isupper(), not n[:1].isupper(), n))
    for symbol in exported:
        assert hasattr(module, symbol), f"{name}.{symbol} is in __all__ but missing"


def test_package_is_typed():
    assert (Path(think3d.__file__).parent / "py.typed").is_file()


def test_errors_form_one_tree():
    from think3d import errors

    for name in errors.__all__:
        assert issubclass(getattr(errors, name), errors.Think3DError)
