"""UNet (Ronneberger et al. 2015), the thesis's choice for low-data cane segmentation (Sec. 4.3.1)."""

from __future__ import annotations

import torch
from torch import nn

from phenoskel.segmentation.models._common import conv_bn_relu, pad_to_multiple


def _double_conv(c_in: int, c_out: int) -> nn.Sequential:
    return nn.Sequential(conv_bn_relu(c_in, c_out), conv_bn_relu(c_out, c_out))


class UNet(nn.Module):
    """Encoder-decoder with skip connections at every scale.

    Parameters
    ----------
    num_classes : int
        Output channels (6 for the vine classes).
    width : int
        Channels of the first level; level ``i`` has ``width * 2**i``. ``width=8`` gives a
        ~0.5 M-parameter model (~2 MB) that trains on a CPU; the original UNet uses 64.
    depth : int
        Number of 2x down-samplings; the input is padded to a multiple of ``2**depth``.
    in_channels : int
        Input channels (3 for RGB).

    Examples
    --------
    >>> model = UNet(num_classes=6, width=4, depth=2).eval()
    >>> model(torch.zeros(1, 3, 37, 51)).shape
    torch.Size([1, 6, 37, 51])
    """

    def __init__(self, num_classes: int = 6, *, width: int = 8, depth: int = 4, in_channels: int = 3):
        super().__init__()
        if depth < 1 or width < 1:
            raise ValueError(f"UNet needs depth >= 1 and width >= 1, got depth={depth}, width={width}")
        channels = [width * 2**i for i in range(depth + 1)]
        self.stride = 2**depth
        self.inlet = _double_conv(in_channels, channels[0])
        self.down = nn.ModuleList(_double_conv(channels[i], channels[i + 1]) for i in range(depth))
        self.pool = nn.MaxPool2d(2)
        self.up = nn.ModuleList(
            nn.ConvTranspose2d(channels[i + 1], channels[i], 2, stride=2) for i in reversed(range(depth))
        )
        self.fuse = nn.ModuleList(_double_conv(2 * channels[i], channels[i]) for i in reversed(range(depth)))
        self.head = nn.Conv2d(channels[0], num_classes, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x, (h, w) = pad_to_multiple(x, self.stride)
        skips = [self.inlet(x)]
        for down in self.down:
            skips.append(down(self.pool(skips[-1])))
        y = skips.pop()
        for up, fuse in zip(self.up, self.fuse):
            y = fuse(torch.cat([skips.pop(), up(y)], dim=1))
        return self.head(y)[..., :h, :w]
