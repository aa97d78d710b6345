"""Our Pi3 network: shapes, rotations, equivariance, batching, strict loading, official keys."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file, save_file

from think3d.errors import InvalidInputError, MissingWeightsError
from think3d.recon.pi3 import Pi3, Pi3Config, load_pi3
from think3d.recon.pi3.weights import resolve_weights

from .conftest import TINY


def run(network: Pi3, images: torch.Tensor):
    with torch.inference_mode():
        return network(images)


def test_output_shapes(tiny_pi3):
    images = torch.rand(2, 3, 3, 28, 42)
    out = run(tiny_pi3, images)
    assert out.points.shape == out.local_points.shape == (2, 3, 28, 42, 3)
    assert out.conf.shape == (2, 3, 28, 42, 1)
    assert out.camera_poses.shape == (2, 3, 4, 4)
    assert all(t.dtype == torch.float32 for t in (out.points, out.conf, out.camera_poses))
    assert out["points"] is out.points  # the official dict-style access


def test_camera_poses_are_proper_rotations(tiny_pi3):
    poses = run(tiny_pi3, torch.rand(1, 4, 3, 28, 28)).camera_poses[0]
    rotations = poses[:, :3, :3].double()
    eye = torch.eye(3, dtype=torch.float64).expand(4, 3, 3)
    torch.testing.assert_close(rotations.transpose(1, 2) @ rotations, eye, atol=1e-5, rtol=0)
    torch.testing.assert_close(
        torch.det(rotations), torch.ones(4, dtype=torch.float64), atol=1e-5, rtol=0
    )
    torch.testing.assert_close(poses[:, 3], torch.tensor([0, 0, 0, 1.0]).expand(4, 4))


def test_world_points_are_the_posed_local_points(tiny_pi3):
    out = run(tiny_pi3, torch.rand(1, 2, 3, 28, 28))
    poses = out.camera_poses[0]
    expected = torch.einsum("nij,nhwj->nhwi", poses[:, :3, :3], out.local_points[0])
    expected = expected + poses[:, None, None, :3, 3]
    torch.testing.assert_close(out.points[0], expected, atol=1e-5, rtol=1e-5)
    # local points are (x̂ z, ŷ z, z) with z = exp(·) > 0
    assert (out.local_points[..., 2] > 0).all()


def test_permutation_equivariance(tiny_pi3):
    """No reference view, no view index: permuting the views permutes every output."""
    images = torch.rand(1, 4, 3, 28, 42)
    order = torch.tensor([2, 0, 3, 1])
    base = run(tiny_pi3, images)
    permuted = run(tiny_pi3, images[:, order])
    for name in ("points", "local_points", "conf", "camera_poses"):
        torch.testing.assert_close(
            getattr(permuted, name), getattr(base, name)[:, order], atol=2e-5, rtol=1e-4
        )


def test_views_interact_through_global_attention(tiny_pi3):
    """Counter-check for equivariance: changing one view changes the others' outputs."""
    images = torch.rand(1, 3, 3, 28, 28)
    changed = images.clone()
    changed[0, 2] = torch.rand(3, 28, 28)
    a, b = run(tiny_pi3, images), run(tiny_pi3, changed)
    assert not torch.allclose(a.points[0, 0], b.points[0, 0], atol=1e-4)


def test_batch_equals_separate_runs(tiny_pi3):
    images = torch.rand(2, 3, 3, 28, 28)
    both = run(tiny_pi3, images)
    for b in range(2):
        one = run(tiny_pi3, images[b : b + 1])
        for name in ("points", "conf", "camera_poses"):
            torch.testing.assert_close(
                getattr(both, name)[b], getattr(one, name)[0], atol=1e-5, rtol=1e-5
            )


def test_rejects_sizes_that_are_not_patch_multiples(tiny_pi3):
    with pytest.raises(ValueError, match="multiples of 14"):
        run(tiny_pi3, torch.rand(1, 1, 3, 30, 28))


def test_single_view_works(tiny_pi3):
    out = run(tiny_pi3, torch.rand(1, 1, 3, 28, 28))
    assert out.points.shape == (1, 1, 28, 28, 3) and torch.isfinite(out.points).all()


def test_strict_load_round_trip_is_bit_exact(tiny_checkpoint: Path, tiny_pi3):
    loaded = load_pi3(tiny_checkpoint)
    assert loaded.config == TINY  # depths and widths read from the checkpoint
    reference = tiny_pi3.state_dict()
    for key, value in loaded.state_dict().items():
        assert torch.equal(value, reference[key]), key
    images = torch.rand(1, 2, 3, 28, 28)
    torch.testing.assert_close(
        run(loaded, images).points, run(tiny_pi3, images).points, atol=0, rtol=0
    )


def test_depths_are_inferred_from_the_checkpoint(tmp_path: Path):
    config = Pi3Config(
        dim=64,
        head_dim=32,
        encoder_depth=3,
        pos_grid=3,
        mlp_hidden=96,
        decoder_depth=6,
        head_decoder_depth=2,
        head_decoder_dim=48,
        camera_dim=16,
    )
    path = tmp_path / "pruned.safetensors"
    save_file(Pi3(config).state_dict(), str(path))
    assert load_pi3(path).config == config


@pytest.mark.parametrize("fault", ["missing", "extra", "shape"])
def test_strict_load_names_the_bad_tensor(tiny_checkpoint: Path, tmp_path: Path, fault: str):
    state = load_file(str(tiny_checkpoint))
    if fault == "missing":
        del state["decoder.1.attn.q_norm.bias"]
        name = "decoder.1.attn.q_norm.bias"
    elif fault == "extra":
        state["decoder.1.attn.extra"] = torch.zeros(3)
        name = "decoder.1.attn.extra"
    else:
        state["camera_head.fc_t.weight"] = torch.zeros(4, 32)
        name = "camera_head.fc_t.weight"
    path = tmp_path / "bad.safetensors"
    save_file(state, str(path))
    with pytest.raises(InvalidInputError, match=name.replace(".", r"\.")):
        load_pi3(path)


OFFICIAL_PREFIXES = {  # from shared/reference/pi3.md §4: (tensors, elements)
    "register_token": (1, 5_120),
    "image_mean": (1, 3),
    "image_std": (1, 3),
    "encoder.": (343, 304_371_712),
    "decoder.": (648, 453_547_008),
    "point_decoder.": (64, 66_128_896),
    "conf_decoder.": (64, 66_128_896),
    "camera_decoder.": (64, 65_604_096),
    "point_head.": (2, 602_700),
    "conf_head.": (2, 200_900),
    "camera_head.": (20, 2_107_404),
}


def test_full_size_architecture_matches_the_official_state_dict():
    with torch.device("meta"):
        network = Pi3()
    state = network.state_dict()
    assert len(state) == 1210
    assert sum(p.numel() for p in network.parameters()) == 958_696_732
    assert sum(b.numel() for b in network.buffers()) == 6
    found: dict[str, list[int]] = defaultdict(lambda: [0, 0])
    for key, value in state.items():
        prefix = next(p for p in OFFICIAL_PREFIXES if key == p or key.startswith(p))
        found[prefix][0] += 1
        found[prefix][1] += value.numel()
    assert {k: tuple(v) for k, v in found.items()} == OFFICIAL_PREFIXES
    shapes = {key: tuple(value.shape) for key, value in state.items()}
    assert shapes["encoder.pos_embed"] == (1, 1370, 1024)
    assert shapes["encoder.register_tokens"] == (1, 4, 1024)
    assert shapes["register_token"] == (1, 1, 5, 1024)
    assert shapes["encoder.patch_embed.proj.weight"] == (1024, 3, 14, 14)
    assert shapes["decoder.35.attn.q_norm.weight"] == (64,)
    assert shapes["decoder.0.ls1.gamma"] == (1024,)
    assert "point_decoder.blocks.0.ls1.gamma" not in shapes  # head decoders: no LayerScale
    assert shapes["point_decoder.projects.weight"] == (1024, 2048)
    assert shapes["camera_decoder.linear_out.weight"] == (512, 1024)
    assert shapes["point_head.proj.weight"] == (588, 1024)
    assert shapes["conf_head.proj.weight"] == (196, 1024)
    assert shapes["camera_head.fc_rot.weight"] == (9, 512)
    assert shapes["camera_head.res_conv.1.res_conv3.weight"] == (512, 512)
    assert shapes["camera_head.more_mlps.2.weight"] == (512, 512)
    assert Pi3Config.from_shapes(shapes) == Pi3Config()


def test_qk_norm_eps_and_layer_scale_init_follow_the_release():
    network = Pi3(TINY)
    assert network.decoder[0].attn.q_norm.eps == 1e-5  # torch default, unlike the blocks
    assert network.decoder[0].norm1.eps == 1e-6
    assert float(network.decoder[0].ls1.gamma[0].detach()) == pytest.approx(0.01)
    assert float(network.encoder.blocks[0].ls1.gamma[0].detach()) == 1.0


def test_weights_from_a_path_or_the_environment(tiny_checkpoint: Path, monkeypatch):
    assert resolve_weights(tiny_checkpoint) == tiny_checkpoint
    monkeypatch.setenv("THINK3D_PI3_WEIGHTS", str(tiny_checkpoint))
    assert resolve_weights() == tiny_checkpoint
    with pytest.raises(MissingWeightsError, match="does not exist"):
        resolve_weights("/nonexistent/model.safetensors")


def test_offline_without_weights_says_how_to_get_them(tmp_path: Path, monkeypatch):
    monkeypatch.delenv("THINK3D_PI3_WEIGHTS", raising=False)
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path / "hub"))
    with pytest.raises(MissingWeightsError) as error:
        resolve_weights()
    message = str(error.value)
    assert "huggingface.co/yyfz233/Pi3" in message and "--weights" in message
    assert "CC BY-NC 4.0" in message


def test_weights_found_in_the_hub_cache_offline(tiny_checkpoint: Path, tmp_path: Path, monkeypatch):
    """The real huggingface_hub lookup, against a cache laid out as the hub lays it out."""
    monkeypatch.delenv("THINK3D_PI3_WEIGHTS", raising=False)
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    hub = tmp_path / "hub"
    monkeypatch.setenv("HF_HUB_CACHE", str(hub))
    commit = "0123456789abcdef0123456789abcdef01234567"
    repo = hub / "models--yyfz233--Pi3"
    (repo / "refs").mkdir(parents=True)
    (repo / "refs" / "main").write_text(commit)
    snapshot = repo / "snapshots" / commit
    snapshot.mkdir(parents=True)
    (snapshot / "model.safetensors").write_bytes(tiny_checkpoint.read_bytes())
    import huggingface_hub.constants as constants

    monkeypatch.setattr(constants, "HF_HUB_OFFLINE", True)
    monkeypatch.setattr(constants, "HF_HUB_CACHE", str(hub))
    path = resolve_weights()
    assert path.read_bytes() == tiny_checkpoint.read_bytes()
    assert load_pi3(path).config == TINY
