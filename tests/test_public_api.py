"""The public API: names re-exported in sorted __all__, all importable, typed package."""

from __future__ import annotations

import importlib
import json
import warnings
from pathlib import Path

import numpy as np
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
    "think3d.agent.tools",
    "think3d.models",
    "think3d.bench",
    "think3d.bench.scoring",
    "think3d.bench.benchmarks",
    "think3d.sandbox",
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
    from think3d.agent.tools import Ablation, ViewPreset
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


PUBLIC = json.loads((Path(__file__).parent / "public_api.json").read_text())
"""Every public name of a release (module → names): a name may leave ``__all__`` only with a
deprecation, and a new public name is added here (so that a later removal is caught)."""


@pytest.mark.parametrize("name", sorted(PUBLIC))
def test_no_public_name_disappears_without_a_deprecation(name: str):
    module = importlib.import_module(name)
    for symbol in PUBLIC[name]:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            assert hasattr(module, symbol), (
                f"{name}.{symbol} was public and is gone: keep it working for one minor version "
                "with a DeprecationWarning naming its successor (think3d._deprecation)"
            )
        if symbol not in module.__all__ and symbol != "extract_answer":  # warns when called
            assert any(issubclass(w.category, DeprecationWarning) for w in caught), (
                f"{name}.{symbol} left __all__ without a DeprecationWarning"
            )
    added = sorted(set(module.__all__) - set(PUBLIC[name]))
    assert not added, f"new public names in {name}: add {added} to tests/public_api.json"


def test_the_renamed_names_and_keywords_of_the_last_release_still_work():
    from think3d import recon, render, synthetic
    from think3d.bench import scoring
    from think3d.images import load_images

    scene = synthetic.demo_room(48, 36)
    with pytest.warns(DeprecationWarning, match="think3d.images.load_images"):
        assert recon.load_images is load_images
    view, options = render.ViewOptions(), render.RenderOptions()
    with pytest.warns(DeprecationWarning, match="view_options|render_options"):
        old = render.render_view(scene, 1, "global", 30.0, 20.0, 64, view=view, options=options)
    new = render.render_view(scene, 1, "global", 30.0, 20.0, 64, view_options=render.ViewOptions(),
                             render_options=render.RenderOptions())  # fmt: skip
    assert np.array_equal(old.image, new.image)
    camera = scene.camera(1)
    with pytest.warns(DeprecationWarning, match="render_options"):
        drawn = render.render_points(scene.points, scene.colors, camera,
                                     options=render.RenderOptions(splat=2))  # fmt: skip
    expected = render.render_points(scene.points, scene.colors, camera,
                                    render_options=render.RenderOptions(splat=2))  # fmt: skip
    assert np.array_equal(drawn.image, expected.image)
    with pytest.warns(DeprecationWarning, match="BackendOptions"):
        backend = recon.create_backend("colmap", threads=1)
    assert type(backend).__name__ == "ColmapReconstructor"
    with pytest.raises(render.InvalidInputError, match="view_options= only"):
        render.render_view(scene, 1, "ego", view=render.ViewOptions(),
                           view_options=render.ViewOptions())  # fmt: skip
    with pytest.warns(DeprecationWarning, match="read_answer"):
        assert scoring.extract_answer("<answer>B</answer>", "blink", "AB") == ("B", "tag")


def test_the_clis_benchmark_names_are_the_registrys():
    from think3d.bench.benchmarks import BENCHMARK_RECORDS
    from think3d.cli import _app

    assert tuple(BENCHMARK_RECORDS) == _app.BENCHMARK_NAMES
