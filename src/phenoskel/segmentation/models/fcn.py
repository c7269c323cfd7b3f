"""FCN-8s style fully convolutional network (Long et al. 2015), one of the Sec. 4.3.1 baselines."""

from __future__ import annotations

import torch
from torch import nn

from phenoskel.segmentation.models._common import conv_bn_relu, pad_to_multiple, resize_to


class FCN(nn.Module):
    """A plain convolutional encoder whose class scores at 1/8, 1/16 and 1/32 are summed.

    Unlike UNet there is no learned decoder: coarse scores are up-sampled bilinearly and added
    to finer ones (the FCN-8s skip scheme), then up-sampled to the input size.

    Parameters
    ----------
    num_classes : int
        Output channels.
    width : int
        Channels of the first stage; stage ``i`` has ``width * 2**i`` (5 stages, stride 32).
    in_channels : int
        Input channels.

    Examples
    --------
    >>> FCN(width=4).eval()(torch.zeros(1, 3, 33, 47)).shape
    torch.Size([1, 6, 33, 47])
    """

    def __init__(self, num_classes: int = 6, *, width: int = 8, in_channels: int = 3):
        super().__init__()
        channels = [width * 2**i for i in range(5)]
        self.stride = 32
        stages, c_prev = [], in_channels
        for c in channels:
            stages.append(nn.Sequential(conv_bn_relu(c_prev, c, stride=2), conv_bn_relu(c, c)))
            c_prev = c
        self.stages = nn.ModuleList(stages)
        self.score = nn.ModuleList(nn.Conv2d(c, num_classes, 1) for c in channels[2:])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x, (h, w) = pad_to_multiple(x, self.stride)
        features = []
        y = x
        for stage in self.stages:
            y = stage(y)
            features.append(y)
        # Scores from the stride-32, -16 and -8 stages, coarsest first.
        scores = [head(f) for head, f in zip(self.score, features[2:])][::-1]
        logits = scores[0]
        for finer in scores[1:]:
            logits = resize_to(logits, finer.shape[-2:]) + finer
        return resize_to(logits, x.shape[-2:])[..., :h, :w]
