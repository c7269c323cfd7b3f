"""UNet with the heads of the sorghum seed instance model (Sec. 3.3.1).

The thesis fine-tunes an ImageNet-pretrained CenterMask; pretrained backbones cannot be
loaded beside the CPU torch here (docs/sorghum_seeds.md), so the seed model is the project's
plain-torch UNet with four output channels, decoded into instances by
:mod:`phenoskel.sorghum.seed_decode`:

- channels 0-2: logits of background, seed interior and seed boundary;
- channel 3: logit of the seed-centre distance, each pixel's distance to the edge of its seed
  divided by that seed's largest distance (1 on the seed's centre line, falling to 0 at its rim).
"""

from __future__ import annotations

from phenoskel.segmentation.models.unet import UNet

SEED_CHANNELS = 4  # three class logits + one centre-distance logit


class SeedUNet(UNet):
    """A :class:`UNet` whose output is ``(N, 4, H, W)``: three class logits and the distance logit.

    Parameters
    ----------
    num_classes : int
        Output channels; the seed decoder reads 4 (the registry's other callers may ask for any
        number, as of every network here).
    width, depth, in_channels
        As for :class:`UNet`. Seeds are 10-25 px across, so ``depth=3`` (a receptive field of
        about 60 px) sees a seed and its neighbours.

    Examples
    --------
    >>> import torch
    >>> SeedUNet(width=4, depth=2).eval()(torch.zeros(1, 3, 90, 120)).shape
    torch.Size([1, 4, 90, 120])
    """

    def __init__(self, num_classes: int = SEED_CHANNELS, *, width: int = 8, depth: int = 3, in_channels: int = 3):
        super().__init__(num_classes, width=width, depth=depth, in_channels=in_channels)
