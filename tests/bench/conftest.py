"""Benchmark tests reuse the tiny Pi3 networks of the reconstruction tests."""

import os
from pathlib import Path

import pytest

from ..recon.conftest import pinhole_pi3  # noqa: F401  (a fixture, registered by import)
from .fixtures import mindcube_folder


@pytest.fixture
def eval_env(tmp_path: Path, pinhole_pi3):  # noqa: F811  (the imported fixture)
    from safetensors.torch import save_file

    weights = tmp_path / "pinhole.safetensors"
    save_file({k: v.contiguous() for k, v in pinhole_pi3.state_dict().items()}, str(weights))
    data = mindcube_folder(tmp_path / "mindcube", per_setting=4)
    env = {**os.environ, "THINK3D_CACHE_DIR": str(tmp_path / "cache")}
    return data, weights, env
