"""Vision-transformer layers shared by the reconstruction networks (Pi3, Depth Anything 3).

Both networks are DINOv2-style ViT/14s with the same block layout, so their checkpoints'
parameter names (``norm1``, ``attn.qkv``, ``attn.q_norm``, ``ls1.gamma``, ``mlp.fc1`` ...) match
these modules and one implementation serves both.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

__all__ = [
    "IMAGENET_MEAN",
    "IMAGENET_STD",
    "Attention",
    "Block",
    "LayerScale",
    "Mlp",
    "PatchEmbed",
    "RotaryEmbedding2D",
]

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class RotaryEmbedding2D(nn.Module):
    """2D rotary position embedding: the first half of each head rotates with the row, the
    second half with the column; rotate-half style within each half."""

    def __init__(self, head_dim: int, base: float) -> None:
        super().__init__()
        self.head_dim = head_dim
        self.base = base

    def forward(self, tensor: torch.Tensor, positions: torch.Tensor) -> torch.Tensor:
        """``tensor`` (B, heads, L, D); ``positions`` (B, L, 2) integer (row, col)."""
        half = tensor.shape[-1] // 2
        rows = self._rotate(tensor[..., :half], positions[..., 0])
        cols = self._rotate(tensor[..., half:], positions[..., 1])
        return torch.cat([rows, cols], dim=-1)

    def _rotate(self, tensor: torch.Tensor, position: torch.Tensor) -> torch.Tensor:
        # Frequencies are computed here in fp32 (not a buffer), so casting the trunk to bf16
        # never rounds them; one module serves every block.
        quarter = self.head_dim // 4
        exponent = torch.arange(quarter, dtype=torch.float64, device=tensor.device) / quarter
        inv_freq = (1.0 / self.base**exponent).to(torch.float32)
        angles = position.to(torch.float32)[..., None] * inv_freq  # (B, L, D/4)
        angles = torch.cat([angles, angles], dim=-1)[:, None]  # (B, 1, L, D/2)
        cos, sin = angles.cos().to(tensor.dtype), angles.sin().to(tensor.dtype)
        first, second = tensor.chunk(2, dim=-1)
        return tensor * cos + torch.cat([-second, first], dim=-1) * sin


class Attention(nn.Module):
    def __init__(
        self, dim: int, head_dim: int, *, qk_norm: bool, rope: RotaryEmbedding2D | None
    ) -> None:
        super().__init__()
        self.heads = dim // head_dim
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)
        # The release's QK-norm uses the torch default eps (1e-5), unlike the blocks (1e-6).
        self.q_norm = nn.LayerNorm(head_dim) if qk_norm else nn.Identity()
        self.k_norm = nn.LayerNorm(head_dim) if qk_norm else nn.Identity()
        self.rope = rope

    def forward(self, x: torch.Tensor, positions: torch.Tensor | None) -> torch.Tensor:
        batch, length, dim = x.shape
        qkv = self.qkv(x).reshape(batch, length, 3, self.heads, dim // self.heads)
        q, k, v = qkv.permute(2, 0, 3, 1, 4).unbind(0)
        q, k = self.q_norm(q), self.k_norm(k)
        if self.rope is not None and positions is not None:
            q, k = self.rope(q, positions), self.rope(k, positions)
        out = F.scaled_dot_product_attention(q, k, v)
        return self.proj(out.transpose(1, 2).reshape(batch, length, dim))


class LayerScale(nn.Module):
    def __init__(self, dim: int, init: float) -> None:
        super().__init__()
        self.gamma = nn.Parameter(torch.full((dim,), init))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.gamma


class Mlp(nn.Module):
    def __init__(self, dim: int, hidden: int) -> None:
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(F.gelu(self.fc1(x)))


class Block(nn.Module):
    """Pre-norm transformer block (DINOv2 / Pi3 ``BlockRope`` layout)."""

    def __init__(
        self,
        dim: int,
        head_dim: int,
        hidden: int,
        *,
        layer_scale: float | None,
        qk_norm: bool = False,
        rope: RotaryEmbedding2D | None = None,
    ) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=1e-6)
        self.attn = Attention(dim, head_dim, qk_norm=qk_norm, rope=rope)
        self.ls1 = LayerScale(dim, layer_scale) if layer_scale is not None else nn.Identity()
        self.norm2 = nn.LayerNorm(dim, eps=1e-6)
        self.mlp = Mlp(dim, hidden)
        self.ls2 = LayerScale(dim, layer_scale) if layer_scale is not None else nn.Identity()

    def forward(self, x: torch.Tensor, positions: torch.Tensor | None = None) -> torch.Tensor:
        x = x + self.ls1(self.attn(self.norm1(x), positions))
        return x + self.ls2(self.mlp(self.norm2(x)))


class PatchEmbed(nn.Module):
    def __init__(self, patch_size: int, dim: int) -> None:
        super().__init__()
        self.proj = nn.Conv2d(3, dim, kernel_size=patch_size, stride=patch_size)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.proj(x).flatten(2).transpose(1, 2)
