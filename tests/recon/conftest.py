"""Tiny random Pi3 networks and checkpoints, built offline by the tests."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from think3d.recon.pi3.network import Pi3, Pi3Config

TINY = Pi3Config(
    dim=64,
    head_dim=32,
    encoder_depth=2,
    pos_grid=4,
    mlp_hidden=128,
    decoder_depth=4,
    head_decoder_depth=1,
    head_decoder_dim=64,
    camera_dim=32,
)


def tiny_network(seed: int = 0, config: Pi3Config = TINY) -> Pi3:
    torch.manual_seed(seed)
    network = Pi3(config).eval()
    # Random init leaves the LayerScale at 0.01 and the depth head near exp(0): spread the
    # weights so that outputs depend visibly on every input.
    with torch.no_grad():
        for name, parameter in network.named_parameters():
            if name.endswith("gamma"):
                parameter.fill_(0.5)
            elif name in {
                "encoder.pos_embed",
                "encoder.cls_token",
                "register_token",
                "encoder.register_tokens",
            }:
                parameter.normal_(0, 0.5)
    return network


@pytest.fixture(scope="session")
def tiny_pi3() -> Pi3:
    return tiny_network()


@pytest.fixture(scope="session")
def tiny_checkpoint(tmp_path_factory) -> Path:
    from safetensors.torch import save_file

    path = tmp_path_factory.mktemp("pi3") / "tiny.safetensors"
    save_file({k: v.contiguous() for k, v in tiny_network().state_dict().items()}, str(path))
    return path


def pinhole_like_network(seed: int = 0) -> Pi3:
    """A tiny random network whose point head predicts a pinhole-like ray field at depth 1.

    Random heads give rays with no consistent focal length; here the point head ignores its
    input (zero weights) and its bias makes x/z and y/z grow across each 14x14 patch, so the
    least-squares focal length is positive (1 / 0.004 = 250 px) and the depth is exp(0) = 1.
    """
    network = tiny_network(seed)
    patch = network.config.patch_size
    offsets = torch.arange(patch, dtype=torch.float32) - (patch - 1) / 2
    x_rays = (0.004 * offsets)[None, :].expand(patch, patch)  # varies with dx
    y_rays = (0.004 * offsets)[:, None].expand(patch, patch)  # varies with dy
    with torch.no_grad():
        network.point_head.proj.weight.zero_()
        network.point_head.proj.bias.copy_(
            torch.cat([x_rays.reshape(-1), y_rays.reshape(-1), torch.zeros(patch * patch)])
        )
    return network


@pytest.fixture(scope="session")
def pinhole_pi3() -> Pi3:
    return pinhole_like_network()
