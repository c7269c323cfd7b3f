"""BiSeNet-style two-path network (Yu et al. 2018), one of the Sec. 4.3.1 baselines."""

from __future__ import annotations

import torch
from torch import nn

from phenoskel.segmentation.models._common import conv_bn_relu, pad_to_multiple, resize_to


class _AttentionRefinement(nn.Module):
    """Re-weights the channels of a context feature by its global average (BiSeNet's ARM)."""

    def __init__(self, c_in: int, c_out: int):
        super().__init__()
        self.conv = conv_bn_relu(c_in, c_out)
        self.attention = nn.Sequential(nn.AdaptiveAvgPool2d(1), nn.Conv2d(c_out, c_out, 1), nn.Sigmoid())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.conv(x)
        return x * self.attention(x)


class _FeatureFusion(nn.Module):
    """Concatenates the spatial and context paths and re-weights the result (BiSeNet's FFM)."""

    def __init__(self, c_in: int, c_out: int):
        super().__init__()
        self.conv = conv_bn_relu(c_in, c_out, kernel=1)
        self.attention = nn.Sequential(
            nn.AdaptiveAvgPool2d(1),
            nn.Conv2d(c_out, max(c_out // 4, 1), 1),
            nn.ReLU(inplace=True),
            nn.Conv2d(max(c_out // 4, 1), c_out, 1),
            nn.Sigmoid(),
        )

    def forward(self, spatial: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        x = self.conv(torch.cat([spatial, context], dim=1))
        return x + x * self.attention(x)


class BiSeNet(nn.Module):
    """Spatial path (three stride-2 convolutions, 1/8 resolution, wide) beside a context path
    (a deeper, narrow encoder to 1/32 with attention refinement and a global-context vector);
    the two are fused at 1/8 and up-sampled to the input size.

    Parameters
    ----------
    num_classes : int
        Output channels.
    width : int
        Base channel count: the spatial path uses ``4 * width``, the context path goes from
        ``width`` to ``16 * width``.
    in_channels : int
        Input channels.

    Examples
    --------
    >>> BiSeNet(width=4).eval()(torch.zeros(1, 3, 35, 29)).shape
    torch.Size([1, 6, 35, 29])
    """

    def __init__(self, num_classes: int = 6, *, width: int = 8, in_channels: int = 3):
        super().__init__()
        self.stride = 32
        c_sp = 4 * width
        self.spatial = nn.Sequential(
            conv_bn_relu(in_channels, width * 2, stride=2),
            conv_bn_relu(width * 2, c_sp, stride=2),
            conv_bn_relu(c_sp, c_sp, stride=2),
        )
        c = [width, 2 * width, 4 * width, 8 * width, 16 * width]
        self.context = nn.ModuleList(
            [conv_bn_relu(in_channels, c[0], stride=2)]
            + [nn.Sequential(conv_bn_relu(c[i], c[i + 1], stride=2), conv_bn_relu(c[i + 1], c[i + 1])) for i in range(4)]
        )
        self.global_context = nn.Sequential(nn.AdaptiveAvgPool2d(1), conv_bn_relu(c[4], c_sp, kernel=1))
        self.arm16 = _AttentionRefinement(c[3], c_sp)
        self.arm32 = _AttentionRefinement(c[4], c_sp)
        self.fusion = _FeatureFusion(2 * c_sp, c_sp)
        self.head = nn.Sequential(conv_bn_relu(c_sp, c_sp), nn.Conv2d(c_sp, num_classes, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x, (h, w) = pad_to_multiple(x, self.stride)
        spatial = self.spatial(x)
        features = []
        y = x
        for stage in self.context:
            y = stage(y)
            features.append(y)
        f16, f32 = features[3], features[4]
        context = self.arm32(f32) + self.global_context(f32)
        context = resize_to(context, f16.shape[-2:]) + self.arm16(f16)
        context = resize_to(context, spatial.shape[-2:])
        logits = self.head(self.fusion(spatial, context))
        return resize_to(logits, x.shape[-2:])[..., :h, :w]
