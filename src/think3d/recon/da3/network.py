"""The Depth Anything 3 network in plain PyTorch, written from ``shared/reference/da3.md``.

A DINOv2 ViT/14 encodes every view. Blocks before ``alt_start`` attend within each view; from
``alt_start`` on, q/k are LayerNorm-ed and rotated by a 2D RoPE, and odd blocks attend over all
tokens of all views. With three or more views the network picks a reference view from the
first tokens entering block ``alt_start - 1`` and moves it first; the first token of every view
then becomes a camera token (one for the reference view, one for the others). Four block
outputs (each concatenated with the local block before it) feed a DualDPT head (depth and a
ray map) and the first token of the last one a small camera decoder (pose and fields of view).

Parameter names follow the released checkpoints (without their ``model.`` prefix), so the
files load strictly; widths come from the tensors (:meth:`DA3Config.from_shapes`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from think3d.recon.vit import Block, PatchEmbed, RotaryEmbedding2D

__all__ = ["PATCH_SIZE", "RAY_NORM", "DA3Config", "DA3Network"]

PATCH_SIZE = 14
_HEAD_DIM = 64
# Block outputs read by the head, per ViT width: the released SMALL and BASE presets (12 blocks,
# alternating attention from block 4). LARGE/GIANT use other indices and are not built here.
_PRESETS = {384: ("small", (5, 7, 9, 11)), 768: ("base", (5, 7, 9, 11))}
RAY_NORM = "head.scratch.output_conv2_aux.{level}.2"
"""Where the one shared ray-head LayerNorm sits at each level (the file has level 0 only)."""


@dataclass(frozen=True)
class DA3Config:
    """The architecture, as read from a checkpoint's tensor shapes."""

    preset: str
    dim: int
    depth: int
    alt_start: int
    out_layers: tuple[int, ...]
    pos_grid: int
    features: int
    out_channels: tuple[int, int, int, int]
    camera_hidden: tuple[int, int]

    @property
    def heads(self) -> int:
        return self.dim // _HEAD_DIM

    @classmethod
    def released(cls, preset: str) -> DA3Config:
        """The architecture of the released DA3-SMALL (``"small"``) or DA3-BASE (``"base"``):
        what their checkpoints' shapes give (benchmarks build full-size networks from it)."""
        widths = {"small": (384, 64), "base": (768, 128)}
        if preset not in widths:
            raise ValueError(f"preset: {preset!r}; use 'small' or 'base'")
        dim, features = widths[preset]
        return cls(
            preset=preset,
            dim=dim,
            depth=12,
            alt_start=4,
            out_layers=_PRESETS[dim][1],
            pos_grid=37,
            features=features,
            out_channels=(dim // 8, dim // 4, dim // 2, dim),
            camera_hidden=(2 * dim, 2 * dim),
        )

    @classmethod
    def from_shapes(cls, shapes: Mapping[str, tuple[int, ...]]) -> DA3Config:
        """Read the widths from ``name → shape`` (names without the ``model.`` prefix).

        Raises:
            KeyError: a tensor every DA3 checkpoint has is absent.
            ValueError: a ViT width other than the SMALL (384) or BASE (768) presets.
        """
        dim = shapes["backbone.pretrained.patch_embed.proj.weight"][0]
        if dim >= 1024:
            raise ValueError(
                f"a DA3 backbone of width {dim} (LARGE/GIANT): only the SMALL (384) and BASE (768) "
                "layouts are built; LARGE and GIANT are CC BY-NC 4.0 and read other blocks"
            )
        # Narrower widths are the test checkpoints' (the SMALL/BASE layout, fewer channels).
        preset, out_layers = _PRESETS.get(dim, ("custom", (5, 7, 9, 11)))
        depth = 1 + max(
            int(name.split(".")[3])
            for name in shapes
            if name.startswith("backbone.pretrained.blocks.")
        )
        alt_start = min(
            int(name.split(".")[3])
            for name in shapes
            if name.startswith("backbone.pretrained.blocks.") and ".attn.q_norm." in name
        )
        if depth != 12 or dim % _HEAD_DIM:
            raise ValueError(f"a DA3 backbone of {depth} blocks of width {dim}: expected 12 x 64k")
        c0, c1, c2, c3 = (shapes[f"head.projects.{k}.weight"][0] for k in range(4))
        return cls(
            preset=preset,
            dim=dim,
            depth=depth,
            alt_start=alt_start,
            out_layers=out_layers,
            pos_grid=math.isqrt(shapes["backbone.pretrained.pos_embed"][1] - 1),
            features=shapes["head.scratch.layer1_rn.weight"][0],
            out_channels=(c0, c1, c2, c3),
            camera_hidden=(
                shapes["cam_dec.backbone.0.weight"][0],
                shapes["cam_dec.backbone.2.weight"][0],
            ),
        )


class Backbone(nn.Module):
    """The ViT with alternating attention; ``pretrained`` holds the checkpoint's names."""

    def __init__(self, config: DA3Config) -> None:
        super().__init__()
        self.config = config
        self.pretrained = _ViT(config)

    def forward(self, x: torch.Tensor) -> tuple[list[torch.Tensor], torch.Tensor]:
        """``x`` (B, N, 3, H, W) → the head's four feature maps (B, N, h·w, 2D) and the camera
        decoder's input (B, N, 2D), all in input view order."""
        vit, config = self.pretrained, self.config
        batch, views, _, height, width = x.shape
        rows, cols = height // PATCH_SIZE, width // PATCH_SIZE
        tokens = vit.embed(x.flatten(0, 1), rows, cols).unflatten(0, (batch, views))
        local_positions, global_positions = _rope_positions(rows, cols, x.device)
        order: torch.Tensor | None = None
        local = tokens
        outputs: list[torch.Tensor] = []
        for index, block in enumerate(vit.blocks):
            if index == config.alt_start - 1 and views >= 3:
                order = _reference_order(tokens[:, :, 0])
                tokens = _gather_views(tokens, order)
            if index == config.alt_start:
                camera = vit.camera_token[0]  # (2, D): reference view, other views
                first = torch.cat([camera[:1], camera[1:].expand(views - 1, -1)])
                tokens = torch.cat(
                    [first[None, :, None].expand(batch, -1, -1, -1), tokens[:, :, 1:]], 2
                )
            rotary = index >= config.alt_start
            if rotary and index % 2 == 1:  # global: every token of every view
                flat = tokens.flatten(1, 2)
                positions = global_positions.repeat(views, 1)[None].expand(batch, -1, -1)
                tokens = block(flat, positions).unflatten(1, (views, -1))
            else:
                local_rope = local_positions[None].expand(batch * views, -1, -1) if rotary else None
                tokens = block(tokens.flatten(0, 1), local_rope).unflatten(0, (batch, views))
                local = tokens
            if index in config.out_layers:
                joined = torch.cat([local, tokens], dim=-1)
                outputs.append(joined if order is None else _restore_views(joined, order))
        camera_input = outputs[-1][:, :, 0]  # before the final norm, as the decoder was trained
        dim = config.dim
        features = [
            torch.cat([out[..., :dim], vit.norm(out[..., dim:])], dim=-1)[:, :, 1:]
            for out in outputs
        ]
        return features, camera_input


class _ViT(nn.Module):
    def __init__(self, config: DA3Config) -> None:
        super().__init__()
        dim = config.dim
        self.patch_embed = PatchEmbed(PATCH_SIZE, dim)
        self.cls_token = nn.Parameter(torch.zeros(1, 1, dim))
        self.camera_token = nn.Parameter(torch.zeros(1, 2, dim))
        self.pos_embed = nn.Parameter(torch.zeros(1, 1 + config.pos_grid**2, dim))
        rope = RotaryEmbedding2D(_HEAD_DIM, base=100.0)
        self.blocks = nn.ModuleList(
            Block(
                dim,
                _HEAD_DIM,
                4 * dim,
                layer_scale=1.0,
                qk_norm=index >= config.alt_start,
                rope=rope if index >= config.alt_start else None,
            )
            for index in range(config.depth)
        )
        self.norm = nn.LayerNorm(dim)

    def embed(self, images: torch.Tensor, rows: int, cols: int) -> torch.Tensor:
        """(V, 3, H, W) → (V, 1 + rows·cols, D): cls + patches + position embedding."""
        patches = self.patch_embed(images)
        cls = self.cls_token.expand(patches.shape[0], -1, -1)
        return torch.cat([cls, patches], dim=1) + self._position_table(rows, cols)

    def _position_table(self, rows: int, cols: int) -> torch.Tensor:
        table = self.pos_embed
        grid = math.isqrt(table.shape[1] - 1)
        if rows == cols == grid:
            return table
        patches = table[:, 1:].float().reshape(1, grid, grid, -1).permute(0, 3, 1, 2)
        # Scale factors, not an output size: the official interpolation (with DINOv2's 0.1
        # offset) computes its sampling positions from them.
        patches = F.interpolate(
            patches,
            scale_factor=((rows + 0.1) / grid, (cols + 0.1) / grid),
            mode="bicubic",
            align_corners=False,
            antialias=False,
        )
        patches = patches.permute(0, 2, 3, 1).reshape(1, rows * cols, -1)
        return torch.cat([table[:, :1].float(), patches], dim=1).to(table.dtype)


def _rope_positions(
    rows: int, cols: int, device: torch.device
) -> tuple[torch.Tensor, torch.Tensor]:
    """(row + 1, col + 1) per patch for local blocks, (1, 1) for global ones; (0, 0) for the
    first token in both. Shapes (1 + rows·cols, 2)."""
    grid = torch.cartesian_prod(
        torch.arange(rows, device=device), torch.arange(cols, device=device)
    )
    first = torch.zeros(1, 2, dtype=grid.dtype, device=device)
    local = torch.cat([first, grid + 1])
    global_ = torch.cat([first, torch.ones_like(grid)])
    return local, global_


def _reference_order(first_tokens: torch.Tensor) -> torch.Tensor:
    """The view order ``[reference, the others in input order]`` per batch item, (B, N).

    ``saddle_balanced``: per view, the mean cosine similarity of its first token to the other
    views', the token's L2 norm and the variance of the normalised token; each min-max
    normalised across views; the reference has the smallest sum of distances to 0.5.
    """
    tokens = first_tokens.float()
    views = tokens.shape[1]
    unit = F.normalize(tokens, dim=-1)
    similarity = unit @ unit.transpose(1, 2)
    mean_similarity = (similarity.sum(-1) - similarity.diagonal(dim1=1, dim2=2)) / (views - 1)
    metrics = [mean_similarity, tokens.norm(dim=-1), unit.var(dim=-1, unbiased=True)]
    score = sum(
        (
            (m - m.amin(1, keepdim=True))
            / (m.amax(1, keepdim=True) - m.amin(1, keepdim=True) + 1e-8)
            - 0.5
        ).abs()
        for m in metrics
    )
    reference = score.argmin(dim=1)  # (B,)
    every = torch.arange(views, device=tokens.device)[None].expand(len(reference), -1)
    others = every[every != reference[:, None]].reshape(len(reference), views - 1)
    return torch.cat([reference[:, None], others], dim=1)


def _gather_views(tokens: torch.Tensor, order: torch.Tensor) -> torch.Tensor:
    index = order[:, :, None, None].expand(-1, -1, *tokens.shape[2:])
    return tokens.gather(1, index)


def _restore_views(tokens: torch.Tensor, order: torch.Tensor) -> torch.Tensor:
    return _gather_views(tokens, order.argsort(dim=1))


class _ResidualConvUnit(nn.Module):
    def __init__(self, features: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(features, features, 3, padding=1)
        self.conv2 = nn.Conv2d(features, features, 3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.conv2(F.relu(self.conv1(F.relu(x))))


class _FusionBlock(nn.Module):
    """RefineNet step: (+ lateral residual) → residual unit → bilinear resize → 1x1 conv."""

    def __init__(self, features: int, lateral: bool = True) -> None:
        super().__init__()
        if lateral:
            self.resConfUnit1 = _ResidualConvUnit(features)  # the checkpoint's spelling
        self.resConfUnit2 = _ResidualConvUnit(features)
        self.out_conv = nn.Conv2d(features, features, 1)

    def forward(
        self,
        x: torch.Tensor,
        lateral: torch.Tensor | None = None,
        size: tuple[int, int] | None = None,
    ) -> torch.Tensor:
        if lateral is not None:
            x = x + self.resConfUnit1(lateral)
        x = self.resConfUnit2(x)
        if size is None:
            x = F.interpolate(x, scale_factor=2.0, mode="bilinear", align_corners=True)
        else:
            x = F.interpolate(x, size=size, mode="bilinear", align_corners=True)
        return self.out_conv(x)


class _Permute(nn.Module):
    def __init__(self, *dims: int) -> None:
        super().__init__()
        self.dims = dims

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x.permute(*self.dims)


class _Scratch(nn.Module):
    def __init__(self, config: DA3Config) -> None:
        super().__init__()
        features, half = config.features, config.features // 2
        for level, channels in enumerate(config.out_channels, start=1):
            setattr(
                self, f"layer{level}_rn", nn.Conv2d(channels, features, 3, padding=1, bias=False)
            )
        for suffix in ("", "_aux"):
            for level in range(1, 5):
                setattr(
                    self, f"refinenet{level}{suffix}", _FusionBlock(features, lateral=level < 4)
                )
        self.output_conv1 = nn.Conv2d(features, half, 3, padding=1)
        self.output_conv2 = nn.Sequential(
            nn.Conv2d(half, 32, 3, padding=1), nn.ReLU(), nn.Conv2d(32, 2, 1)
        )
        self.output_conv1_aux = nn.ModuleList(
            nn.Sequential(
                nn.Conv2d(features, half, 3, padding=1),
                nn.Conv2d(half, features, 3, padding=1),
                nn.Conv2d(features, half, 3, padding=1),
                nn.Conv2d(half, features, 3, padding=1),
                nn.Conv2d(features, half, 3, padding=1),
            )
            for _ in range(4)
        )
        # ONE LayerNorm serves all four levels (the checkpoint stores it once, under level 0).
        shared = nn.LayerNorm(32)
        self.output_conv2_aux = nn.ModuleList(
            nn.Sequential(
                nn.Conv2d(half, 32, 3, padding=1),
                _Permute(0, 2, 3, 1),  # LayerNorm over channels
                shared,
                _Permute(0, 3, 1, 2),
                nn.ReLU(),
                nn.Conv2d(32, 7, 1),
            )
            for _ in range(4)
        )


class DualDPT(nn.Module):
    """The head: depth + confidence at H x W, a ray map + confidence at 8h x 8w."""

    def __init__(self, config: DA3Config) -> None:
        super().__init__()
        dim_in = 2 * config.dim
        channels = config.out_channels
        self.norm = nn.LayerNorm(dim_in)
        self.projects = nn.ModuleList(nn.Conv2d(dim_in, c, 1) for c in channels)
        self.resize_layers = nn.ModuleList(
            [
                nn.ConvTranspose2d(channels[0], channels[0], 4, stride=4),
                nn.ConvTranspose2d(channels[1], channels[1], 2, stride=2),
                nn.Identity(),
                nn.Conv2d(channels[3], channels[3], 3, stride=2, padding=1),
            ]
        )
        self.scratch = _Scratch(config)

    def forward(
        self, features: list[torch.Tensor], height: int, width: int
    ) -> dict[str, torch.Tensor]:
        """``features``: four (V, h·w, 2D) maps of V = B·N views."""
        rows, cols = height // PATCH_SIZE, width // PATCH_SIZE
        aspect = width / height
        levels = []
        for stage, tokens in enumerate(features):
            x = self.norm(tokens).transpose(1, 2).reshape(len(tokens), -1, rows, cols)
            x = _add_uv(self.projects[stage](x), aspect)
            levels.append(self.resize_layers[stage](x))
        s = self.scratch
        adapted = [getattr(s, f"layer{k}_rn")(level) for k, level in enumerate(levels, start=1)]
        main = self._fuse(adapted, "")
        ray = self._fuse(adapted, "_aux")
        main = F.interpolate(
            s.output_conv1(main), size=(height, width), mode="bilinear", align_corners=True
        )
        depth_logits = s.output_conv2(_add_uv(main, aspect))
        # Only the finest ray level is an output; the others' convolutions are never needed.
        ray = _add_uv(s.output_conv1_aux[3](ray), aspect)
        ray_logits = s.output_conv2_aux[3](ray).permute(0, 2, 3, 1)
        return {
            "depth": torch.exp(depth_logits[:, 0]),
            "depth_conf": torch.exp(depth_logits[:, 1]) + 1,
            "ray": ray_logits[..., :6],
            "ray_conf": torch.exp(ray_logits[..., 6]) + 1,
        }

    def _fuse(self, levels: list[torch.Tensor], suffix: str) -> torch.Tensor:
        s = self.scratch
        l1, l2, l3, l4 = levels
        out = getattr(s, f"refinenet4{suffix}")(l4, size=l3.shape[2:])
        out = getattr(s, f"refinenet3{suffix}")(out, l3, size=l2.shape[2:])
        out = getattr(s, f"refinenet2{suffix}")(out, l2, size=l1.shape[2:])
        return getattr(s, f"refinenet1{suffix}")(out, l1)


def _add_uv(x: torch.Tensor, aspect: float, ratio: float = 0.1) -> torch.Tensor:
    """Add the sin/cos embedding of a normalised UV grid (x channels first) × ``ratio``."""
    channels, rows, cols = x.shape[1:]
    diagonal = math.sqrt(aspect**2 + 1.0)
    span_x, span_y = aspect / diagonal, 1.0 / diagonal
    u = torch.linspace(-span_x * (cols - 1) / cols, span_x * (cols - 1) / cols, cols, dtype=x.dtype)
    v = torch.linspace(-span_y * (rows - 1) / rows, span_y * (rows - 1) / rows, rows, dtype=x.dtype)
    grid_u, grid_v = torch.meshgrid(u, v, indexing="xy")  # (rows, cols)
    embedding = torch.cat(
        [_sincos(grid_u.reshape(-1), channels // 2), _sincos(grid_v.reshape(-1), channels // 2)],
        dim=-1,
    )
    embedding = embedding.reshape(rows, cols, channels).permute(2, 0, 1).to(x.device, x.dtype)
    return x + ratio * embedding[None]


def _sincos(positions: torch.Tensor, channels: int, base: float = 100.0) -> torch.Tensor:
    omega = torch.arange(channels // 2, dtype=torch.float64) / (channels / 2.0)
    angles = positions.double()[:, None] * (1.0 / base**omega)[None]
    return torch.cat([angles.sin(), angles.cos()], dim=1).float()


class CameraDecoder(nn.Module):
    """First token of the last block pair → world-to-camera [R | t] and pinhole K."""

    def __init__(self, config: DA3Config) -> None:
        super().__init__()
        hidden_1, hidden_2 = config.camera_hidden
        self.backbone = nn.Sequential(
            nn.Linear(2 * config.dim, hidden_1), nn.ReLU(), nn.Linear(hidden_1, hidden_2), nn.ReLU()
        )
        self.fc_t = nn.Linear(hidden_2, 3)
        self.fc_qvec = nn.Linear(hidden_2, 4)
        self.fc_fov = nn.Sequential(nn.Linear(hidden_2, 2), nn.ReLU())

    def forward(
        self, token: torch.Tensor, height: int, width: int
    ) -> tuple[torch.Tensor, torch.Tensor]:
        feature = self.backbone(token)
        translation, quaternion = self.fc_t(feature), self.fc_qvec(feature)
        fov = self.fc_fov(feature)  # (fov_h, fov_w)
        rotation = _quaternion_matrix(quaternion)  # camera-to-world, as decoded
        inverse = rotation.transpose(-1, -2)
        extrinsics = torch.cat([inverse, -(inverse @ translation[..., None])], dim=-1)
        fy = (height / 2) / torch.clamp(torch.tan(fov[..., 0] / 2), min=1e-6)
        fx = (width / 2) / torch.clamp(torch.tan(fov[..., 1] / 2), min=1e-6)
        intrinsics = torch.zeros(*fov.shape[:-1], 3, 3, dtype=fov.dtype, device=fov.device)
        intrinsics[..., 0, 0], intrinsics[..., 1, 1] = fx, fy
        intrinsics[..., 0, 2], intrinsics[..., 1, 2] = width / 2, height / 2
        intrinsics[..., 2, 2] = 1.0
        return extrinsics, intrinsics


def _quaternion_matrix(q: torch.Tensor) -> torch.Tensor:
    """Rotation of a scalar-last quaternion (x, y, z, w), not normalised: 2 / |q|² scales it."""
    x, y, z, w = q.unbind(-1)
    s = 2.0 / (q * q).sum(-1)
    rows = (
        1 - s * (y * y + z * z), s * (x * y - z * w), s * (x * z + y * w),
        s * (x * y + z * w), 1 - s * (x * x + z * z), s * (y * z - x * w),
        s * (x * z - y * w), s * (y * z + x * w), 1 - s * (x * x + y * y),
    )  # fmt: skip
    return torch.stack(rows, dim=-1).reshape(*q.shape[:-1], 3, 3)


class DA3Network(nn.Module):
    """``forward(x)``: ``x`` (B, N, 3, H, W) ImageNet-normalised RGB, H and W multiples of 14 →
    ``depth``, ``depth_conf`` (B, N, H, W); ``ray`` (B, N, 8h, 8w, 6), ``ray_conf``;
    ``extrinsics`` (B, N, 3, 4) world-to-camera; ``intrinsics`` (B, N, 3, 3)."""

    def __init__(self, config: DA3Config) -> None:
        super().__init__()
        self.config = config
        self.backbone = Backbone(config)
        self.head = DualDPT(config)
        self.cam_dec = CameraDecoder(config)

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        if x.ndim != 5 or x.shape[2] != 3:
            raise ValueError(f"x: expected (B, N, 3, H, W), got {tuple(x.shape)}")
        batch, views, _, height, width = x.shape
        if height % PATCH_SIZE or width % PATCH_SIZE:
            raise ValueError(f"x: H and W must be multiples of {PATCH_SIZE}, got {height}x{width}")
        features, camera_input = self.backbone(x)
        head = self.head([f.flatten(0, 1) for f in features], height, width)
        outputs = {key: value.unflatten(0, (batch, views)) for key, value in head.items()}
        outputs["extrinsics"], outputs["intrinsics"] = self.cam_dec(camera_input, height, width)
        return outputs
