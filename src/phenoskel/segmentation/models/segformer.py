"""Compact Segformer-style transformer (Xie et al. 2021), one of the Sec. 4.3.1 baselines.

The thesis fine-tuned an ImageNet-1K pre-trained Segformer; no pre-trained weights can be
downloaded here, so this one trains from scratch like the other three.
"""

from __future__ import annotations

import torch
from torch import nn

from phenoskel.segmentation.models._common import pad_to_multiple, resize_to


class _OverlapPatchEmbed(nn.Module):
    """Strided convolution that turns an image or feature map into a token grid."""

    def __init__(self, c_in: int, c_out: int, *, kernel: int, stride: int):
        super().__init__()
        self.proj = nn.Conv2d(c_in, c_out, kernel, stride=stride, padding=kernel // 2)
        self.norm = nn.LayerNorm(c_out)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, int, int]:
        x = self.proj(x)
        h, w = x.shape[-2:]
        return self.norm(x.flatten(2).transpose(1, 2)), h, w


class _EfficientAttention(nn.Module):
    """Multi-head self-attention whose keys/values come from a grid reduced by ``reduction``."""

    def __init__(self, dim: int, *, heads: int, reduction: int):
        super().__init__()
        self.heads = heads
        self.q = nn.Linear(dim, dim)
        self.kv = nn.Linear(dim, 2 * dim)
        self.proj = nn.Linear(dim, dim)
        self.reduce = nn.Conv2d(dim, dim, reduction, stride=reduction) if reduction > 1 else None
        self.norm = nn.LayerNorm(dim) if reduction > 1 else None

    def forward(self, x: torch.Tensor, h: int, w: int) -> torch.Tensor:
        n, length, dim = x.shape
        q = self.q(x).reshape(n, length, self.heads, dim // self.heads).transpose(1, 2)
        kv_in = x
        if self.reduce is not None:
            grid = x.transpose(1, 2).reshape(n, dim, h, w)
            kv_in = self.norm(self.reduce(grid).flatten(2).transpose(1, 2))
        k, v = self.kv(kv_in).reshape(n, -1, 2, self.heads, dim // self.heads).permute(2, 0, 3, 1, 4)
        out = nn.functional.scaled_dot_product_attention(q, k, v)
        return self.proj(out.transpose(1, 2).reshape(n, length, dim))


class _MixFFN(nn.Module):
    """MLP with a 3x3 depth-wise convolution in between, which gives position information."""

    def __init__(self, dim: int, *, expansion: int = 4):
        super().__init__()
        hidden = dim * expansion
        self.fc1 = nn.Linear(dim, hidden)
        self.dwconv = nn.Conv2d(hidden, hidden, 3, padding=1, groups=hidden)
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x: torch.Tensor, h: int, w: int) -> torch.Tensor:
        x = self.fc1(x)
        n, _, c = x.shape
        x = self.dwconv(x.transpose(1, 2).reshape(n, c, h, w)).flatten(2).transpose(1, 2)
        return self.fc2(nn.functional.gelu(x))


class _Block(nn.Module):
    def __init__(self, dim: int, *, heads: int, reduction: int):
        super().__init__()
        self.norm1, self.norm2 = nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.attention = _EfficientAttention(dim, heads=heads, reduction=reduction)
        self.ffn = _MixFFN(dim)

    def forward(self, x: torch.Tensor, h: int, w: int) -> torch.Tensor:
        x = x + self.attention(self.norm1(x), h, w)
        return x + self.ffn(self.norm2(x), h, w)


class Segformer(nn.Module):
    """Hierarchical transformer encoder (strides 4, 8, 16, 32) with an all-MLP decoder.

    Parameters
    ----------
    num_classes : int
        Output channels.
    width : int
        Token dimension of the first stage; stages use ``width * (1, 2, 5, 8)`` as in MiT-B0's
        ``(32, 64, 160, 256)`` for ``width=32``.
    depths : tuple of int
        Transformer blocks per stage.
    in_channels : int
        Input channels.

    Examples
    --------
    >>> Segformer(width=8).eval()(torch.zeros(1, 3, 41, 23)).shape
    torch.Size([1, 6, 41, 23])
    """

    def __init__(
        self,
        num_classes: int = 6,
        *,
        width: int = 16,
        depths: tuple[int, int, int, int] = (1, 1, 1, 1),
        in_channels: int = 3,
    ):
        super().__init__()
        self.stride = 32
        dims = [width, 2 * width, 5 * width, 8 * width]
        heads = [1, 2, 5, 8]
        reductions = [8, 4, 2, 1]
        self.embeds = nn.ModuleList()
        self.stages = nn.ModuleList()
        self.norms = nn.ModuleList()
        c_prev = in_channels
        for i, dim in enumerate(dims):
            kernel, stride = (7, 4) if i == 0 else (3, 2)
            self.embeds.append(_OverlapPatchEmbed(c_prev, dim, kernel=kernel, stride=stride))
            self.stages.append(
                nn.ModuleList(_Block(dim, heads=heads[i], reduction=reductions[i]) for _ in range(depths[i]))
            )
            self.norms.append(nn.LayerNorm(dim))
            c_prev = dim
        decoder_dim = 4 * width
        self.project = nn.ModuleList(nn.Conv2d(dim, decoder_dim, 1) for dim in dims)
        self.fuse = nn.Sequential(
            nn.Conv2d(4 * decoder_dim, decoder_dim, 1, bias=False),
            nn.BatchNorm2d(decoder_dim),
            nn.ReLU(inplace=True),
        )
        self.head = nn.Conv2d(decoder_dim, num_classes, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x, (h, w) = pad_to_multiple(x, self.stride)
        features = []
        y = x
        for embed, blocks, norm in zip(self.embeds, self.stages, self.norms):
            tokens, gh, gw = embed(y)
            for block in blocks:
                tokens = block(tokens, gh, gw)
            y = norm(tokens).transpose(1, 2).reshape(x.shape[0], -1, gh, gw)
            features.append(y)
        size = features[0].shape[-2:]
        decoded = [resize_to(proj(f), size) for proj, f in zip(self.project, features)]
        logits = self.head(self.fuse(torch.cat(decoded, dim=1)))
        return resize_to(logits, x.shape[-2:])[..., :h, :w]
