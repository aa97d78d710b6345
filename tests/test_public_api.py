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
    "think3d.recon.da3",
    "think3d.extractors",
    "think3d.bench.results",
    "think3d.agent.trajectory",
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


def test_the_network_loaders_are_public_where_the_contract_put_them():
    from think3d import recon
    from think3d.recon import da3, pi3
    from think3d.recon.da3.weights import load_da3
    from think3d.recon.pi3.weights import load_pi3

    assert recon.load_da3 is da3.load_da3 is load_da3
    assert recon.load_pi3 is pi3.load_pi3 is load_pi3
    assert {"DA3Reconstructor", "load_da3"} <= set(da3.__all__)
    assert {"Pi3Reconstructor", "load_pi3"} <= set(pi3.__all__)


def test_importing_recon_does_not_import_torch():
    import subprocess
    import sys

    code = "import sys, think3d.recon; print('torch' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "False"


def test_the_clis_choice_types_are_the_librarys():
    """The CLI spells its Literal choices itself (importing the agent would slow --help)."""
    import typing

    from think3d.agent.loop import PolicyName
    from think3d.agent.tool import Ablation, ViewPreset
    from think3d.cli import _app
    from think3d.models.base import ProtocolName
    from think3d.recon.base import Dtype, Preset

    pairs = [
        (_app.PolicyName, PolicyName),
        (_app.ViewPreset, ViewPreset),
        (_app.ProtocolName, ProtocolName),
        (_app.Ablation, Ablation),
        (_app.Dtype, Dtype),
    ]
    for cli, library in pairs:
        assert typing.get_args(cli) == typing.get_args(library)
    preset_option = typing.get_args(_app.PresetOption)[0]
    assert typing.get_args(preset_option) == typing.get_args(Preset)
