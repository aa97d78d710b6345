"""The Pi3 (π³) network in plain PyTorch, written from ``shared/reference/pi3.md``.

A DINOv2 ViT-L/14 (with 4 registers) encodes every view on its own; 36 blocks alternate
frame-wise and global attention over [5 register tokens + patches] per view with 2D RoPE and
QK-norm; three 5-block head decoders (points, confidence, camera) read the concatenated outputs
of the last two blocks; linear pixel-shuffle heads give per-pixel rays and depth, and an SVD
head gives one camera-to-world pose (OpenCV frame) per view. There is no reference view and no
view index, so the network is permutation-equivariant.

Parameter names follow the official checkpoint exactly, so ``model.safetensors`` loads
strictly. Depths and widths live in :class:`Pi3Config`; :func:`Pi3Config.from_shapes` reads them
from a checkpoint, so pruned or tiny test checkpoints load too.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from think3d.recon.vit import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    Block,
    PatchEmbed,
    RotaryEmbedding2D,
)

__all__ = ["Pi3", "Pi3Config", "Pi3Output"]


@dataclass(frozen=True)
class Pi3Config:
    """Depths and widths of a Pi3 network; the defaults are the released model."""

    patch_size: int = 14
    dim: int = 1024
    head_dim: int = 64
    encoder_depth: int = 24
    encoder_registers: int = 4
    pos_grid: int = 37
    mlp_hidden: int = 4096
    decoder_depth: int = 36
    decoder_registers: int = 5
    head_decoder_depth: int = 5
    head_decoder_dim: int = 1024
    camera_dim: int = 512
    rope_base: float = 100.0

    @property
    def heads(self) -> int:
        return self.dim // self.head_dim

    @classmethod
    def from_shapes(cls, shapes: Mapping[str, tuple[int, ...]]) -> Pi3Config:
        """Read the architecture from a checkpoint's tensor shapes (names as in the release)."""

        def count(prefix: str) -> int:
            indices = {
                key[len(prefix) :].split(".", 1)[0] for key in shapes if key.startswith(prefix)
            }
            return len({int(i) for i in indices if i.isdigit()})

        dim = shapes["encoder.cls_token"][-1]
        return cls(
            patch_size=shapes["encoder.patch_embed.proj.weight"][-1],
            dim=dim,
            head_dim=shapes["decoder.0.attn.q_norm.weight"][0],
            encoder_depth=count("encoder.blocks."),
            encoder_registers=shapes["encoder.register_tokens"][1],
            pos_grid=math.isqrt(shapes["encoder.pos_embed"][1] - 1),
            mlp_hidden=shapes["encoder.blocks.0.mlp.fc1.weight"][0],
            decoder_depth=count("decoder."),
            decoder_registers=shapes["register_token"][2],
            head_decoder_depth=count("point_decoder.blocks."),
            head_decoder_dim=shapes["point_decoder.projects.weight"][0],
            camera_dim=shapes["camera_decoder.linear_out.weight"][0],
        )


@dataclass
class Pi3Output:
    """What :meth:`Pi3.forward` returns (all float32).

    Args:
        points: world points, ``(B, N, H, W, 3)``.
        local_points: camera-frame points ``(x̂ z, ŷ z, z)``, ``(B, N, H, W, 3)``.
        conf: confidence logits, ``(B, N, H, W, 1)`` (apply a sigmoid).
        camera_poses: camera-to-world poses, OpenCV frame, ``(B, N, 4, 4)``.
    """

    points: torch.Tensor
    local_points: torch.Tensor
    conf: torch.Tensor
    camera_poses: torch.Tensor

    def __getitem__(self, name: str) -> torch.Tensor:  # the official dict-style access
        return getattr(self, name)


class Encoder(nn.Module):
    """DINOv2 ViT with registers; returns the normalised patch tokens ``(B, h*w, dim)``."""

    def __init__(self, config: Pi3Config) -> None:
        super().__init__()
        dim = config.dim
        self.patch_size = config.patch_size
        self.patch_embed = PatchEmbed(config.patch_size, dim)
        self.cls_token = nn.Parameter(torch.zeros(1, 1, dim))
        self.pos_embed = nn.Parameter(torch.zeros(1, 1 + config.pos_grid**2, dim))
        self.register_tokens = nn.Parameter(torch.zeros(1, config.encoder_registers, dim))
        self.blocks = nn.ModuleList(
            Block(dim, config.head_dim, config.mlp_hidden, layer_scale=1.0)
            for _ in range(config.encoder_depth)
        )
        self.norm = nn.LayerNorm(dim, eps=1e-6)

    def _position_embedding(self, rows: int, cols: int, dtype: torch.dtype) -> torch.Tensor:
        table = self.pos_embed.float()
        grid = math.isqrt(table.shape[1] - 1)
        if (rows, cols) == (grid, grid):
            return table.to(dtype)
        patches = table[:, 1:].reshape(1, grid, grid, -1).permute(0, 3, 1, 2)
        patches = F.interpolate(patches, size=(rows, cols), mode="bicubic", antialias=True)
        patches = patches.permute(0, 2, 3, 1).reshape(1, rows * cols, -1)
        return torch.cat([table[:, :1], patches], dim=1).to(dtype)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        rows, cols = images.shape[-2] // self.patch_size, images.shape[-1] // self.patch_size
        x = self.patch_embed(images)
        x = torch.cat([self.cls_token.expand(len(x), -1, -1).to(x.dtype), x], dim=1)
        x = x + self._position_embedding(rows, cols, x.dtype)
        # Registers go in after the position embedding (they get none): [CLS, reg, patches].
        registers = self.register_tokens.expand(len(x), -1, -1).to(x.dtype)
        x = torch.cat([x[:, :1], registers, x[:, 1:]], dim=1)
        for block in self.blocks:
            x = block(x)
        return self.norm(x)[:, 1 + registers.shape[1] :]


class HeadDecoder(nn.Module):
    """``projects`` → blocks with RoPE (no QK-norm, no LayerScale) → ``linear_out``."""

    def __init__(self, config: Pi3Config, out_dim: int, rope: RotaryEmbedding2D) -> None:
        super().__init__()
        dim = config.head_decoder_dim
        self.projects = nn.Linear(2 * config.dim, dim)
        self.blocks = nn.ModuleList(
            Block(dim, config.head_dim, 4 * dim, layer_scale=None, rope=rope)
            for _ in range(config.head_decoder_depth)
        )
        self.linear_out = nn.Linear(dim, out_dim)

    def forward(self, x: torch.Tensor, positions: torch.Tensor) -> torch.Tensor:
        x = self.projects(x)
        for block in self.blocks:
            x = block(x, positions)
        return self.linear_out(x)


class PixelShuffleHead(nn.Module):
    """Per patch token, ``channels * p * p`` values → a ``channels`` x (p·h) x (p·w) map."""

    def __init__(self, dim: int, channels: int, patch_size: int) -> None:
        super().__init__()
        self.patch_size = patch_size
        self.proj = nn.Linear(dim, channels * patch_size * patch_size)

    def forward(self, tokens: torch.Tensor, rows: int, cols: int) -> torch.Tensor:
        x = self.proj(tokens).transpose(1, 2).reshape(len(tokens), -1, rows, cols)
        return F.pixel_shuffle(x, self.patch_size).permute(0, 2, 3, 1)  # (B, H, W, C)


class ResidualMlp(nn.Module):
    def __init__(self, dim: int) -> None:
        super().__init__()
        self.res_conv1 = nn.Linear(dim, dim)
        self.res_conv2 = nn.Linear(dim, dim)
        self.res_conv3 = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        residual = F.relu(self.res_conv1(x))
        residual = F.relu(self.res_conv2(residual))
        return x + F.relu(self.res_conv3(residual))


class CameraHead(nn.Module):
    """Patch tokens of one view → a camera-to-world pose (rotation projected onto SO(3))."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.res_conv = nn.ModuleList([ResidualMlp(dim), ResidualMlp(dim)])
        self.more_mlps = nn.Sequential(
            nn.Linear(dim, dim), nn.ReLU(), nn.Linear(dim, dim), nn.ReLU()
        )
        self.fc_t = nn.Linear(dim, 3)
        self.fc_rot = nn.Linear(dim, 9)

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        x = tokens
        for block in self.res_conv:
            x = block(x)
        x = self.more_mlps(x.mean(dim=1))  # one pose per view: pooled over its patch tokens
        translation = self.fc_t(x)
        rotation = _nearest_rotation(F.normalize(self.fc_rot(x).reshape(-1, 3, 3), dim=-1))
        pose = torch.zeros(len(x), 4, 4, dtype=x.dtype, device=x.device)
        pose[:, :3, :3] = rotation
        pose[:, :3, 3] = translation
        pose[:, 3, 3] = 1.0
        return pose


def _nearest_rotation(matrix: torch.Tensor) -> torch.Tensor:
    """Project ``(B, 3, 3)`` onto SO(3) by SVD, flipping the last singular vector if needed."""
    # fp32: torch has no SVD for bf16, and the pose must be exact whatever the trunk ran in.
    u, _, vh = torch.linalg.svd(matrix.float())
    sign = torch.det(u @ vh)
    u = torch.cat([u[..., :2], u[..., 2:] * sign[:, None, None]], dim=-1)
    return u @ vh


class Pi3(nn.Module):
    """The Pi3 network. ``forward(images)`` takes ``(B, N, 3, H, W)`` in [0, 1], H and W
    multiples of the patch size, and returns a :class:`Pi3Output`."""

    image_mean: torch.Tensor  # buffers (registered in __init__), typed for the checker
    image_std: torch.Tensor

    def __init__(self, config: Pi3Config | None = None) -> None:
        super().__init__()
        config = config or Pi3Config()
        self.config = config
        rope = RotaryEmbedding2D(config.head_dim, config.rope_base)
        self.encoder = Encoder(config)
        self.decoder = nn.ModuleList(
            Block(
                config.dim,
                config.head_dim,
                config.mlp_hidden,
                layer_scale=0.01,
                qk_norm=True,
                rope=rope,
            )
            for _ in range(config.decoder_depth)
        )
        self.register_token = nn.Parameter(torch.zeros(1, 1, config.decoder_registers, config.dim))
        self.point_decoder = HeadDecoder(config, config.head_decoder_dim, rope)
        self.conf_decoder = HeadDecoder(config, config.head_decoder_dim, rope)
        self.camera_decoder = HeadDecoder(config, config.camera_dim, rope)
        self.point_head = PixelShuffleHead(config.head_decoder_dim, 3, config.patch_size)
        self.conf_head = PixelShuffleHead(config.head_decoder_dim, 1, config.patch_size)
        self.camera_head = CameraHead(config.camera_dim)
        self.register_buffer("image_mean", torch.tensor(IMAGENET_MEAN).reshape(1, 3, 1, 1))
        self.register_buffer("image_std", torch.tensor(IMAGENET_STD).reshape(1, 3, 1, 1))

    def _positions(self, views: int, rows: int, cols: int, device: torch.device) -> torch.Tensor:
        """(views, registers + rows*cols, 2): patches at (row + 1, col + 1), registers at 0."""
        grid = torch.stack(
            torch.meshgrid(
                torch.arange(rows, device=device), torch.arange(cols, device=device), indexing="ij"
            ),
            -1,
        )
        patches = grid.reshape(-1, 2) + 1
        special = torch.zeros(self.config.decoder_registers, 2, dtype=patches.dtype, device=device)
        return torch.cat([special, patches]).expand(views, -1, -1)

    def _decode(self, tokens: torch.Tensor, batch: int, positions: torch.Tensor) -> torch.Tensor:
        """Alternate frame (even blocks) and global (odd blocks) attention; concat the last two."""
        frames, length, dim = tokens.shape
        views = frames // batch
        outputs = []
        x = tokens
        for index, block in enumerate(self.decoder):
            if index % 2 == 0:
                x = block(x.reshape(frames, length, dim), positions)
            else:
                x = block(
                    x.reshape(batch, views * length, dim),
                    positions.reshape(batch, views * length, 2),
                )
            outputs.append(x.reshape(frames, length, dim))
        return torch.cat(outputs[-2:], dim=-1)

    def forward(self, images: torch.Tensor) -> Pi3Output:
        batch, views, _, height, width = images.shape
        patch = self.config.patch_size
        if height % patch or width % patch:
            raise ValueError(
                f"images: height and width must be multiples of {patch}, got {height}x{width}"
            )
        rows, cols = height // patch, width // patch
        frames = images.reshape(batch * views, 3, height, width)
        frames = (frames - self.image_mean) / self.image_std
        # The encoder's own dtype: in bf16 on CUDA the trunk's weights are bf16, the input too.
        tokens = self.encoder(frames.to(self.encoder.patch_embed.proj.weight.dtype))
        registers = (
            self.register_token.expand(batch, views, -1, -1)
            .reshape(batch * views, -1, self.config.dim)
            .to(tokens.dtype)
        )
        tokens = torch.cat([registers, tokens], dim=1)
        positions = self._positions(batch * views, rows, cols, images.device)
        hidden = self._decode(tokens, batch, positions)
        skip = self.config.decoder_registers
        # Heads and pose maths run in fp32, whatever the trunk ran in.
        with torch.autocast(device_type=images.device.type, enabled=False):
            hidden = hidden.float()
            point_tokens = self.point_decoder(hidden, positions)[:, skip:]
            conf_tokens = self.conf_decoder(hidden, positions)[:, skip:]
            camera_tokens = self.camera_decoder(hidden, positions)[:, skip:]
            rays = self.point_head(point_tokens, rows, cols)
            # The head predicts (x/z, y/z, log z): exp keeps every depth positive, and the
            # camera-frame point is the ray scaled by its depth.
            depth = torch.exp(rays[..., 2:3])
            local_points = torch.cat([rays[..., :2] * depth, depth], dim=-1)
            conf = self.conf_head(conf_tokens, rows, cols)
            poses = self.camera_head(camera_tokens)
            points = torch.einsum("fij,fhwj->fhwi", poses[:, :3, :3], local_points)
            points = points + poses[:, None, None, :3, 3]
        shape = (batch, views, height, width)
        return Pi3Output(
            points=points.reshape(*shape, 3),
            local_points=local_points.reshape(*shape, 3),
            conf=conf.reshape(*shape, 1),
            camera_poses=poses.reshape(batch, views, 4, 4),
        )
