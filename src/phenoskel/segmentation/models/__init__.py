"""Segmentation networks in plain torch and a registry to build them by name (Sec. 4.3.1)."""

from __future__ import annotations

from torch import nn

from phenoskel.segmentation.models.bisenet import BiSeNet
from phenoskel.segmentation.models.fcn import FCN
from phenoskel.segmentation.models.seed_unet import SeedUNet
from phenoskel.segmentation.models.segformer import Segformer
from phenoskel.segmentation.models.unet import UNet

MODELS: dict[str, type[nn.Module]] = {"unet": UNet, "fcn": FCN, "bisenet": BiSeNet, "segformer": Segformer, "seed_unet": SeedUNet}


def build_model(name: str, num_classes: int = 6, **kwargs) -> nn.Module:
    """Build a segmentation network by name.

    Parameters
    ----------
    name : {"unet", "fcn", "bisenet", "segformer", "seed_unet"}
        Architecture, case-insensitive.
    num_classes : int
        Output channels (6: background, cane, cordon, post, leaf, sign).
    **kwargs
        Keyword options of the architecture, e.g. ``width``.

    Returns
    -------
    torch.nn.Module
        Maps (N, 3, H, W) float images to (N, num_classes, H, W) logits, for any H and W.

    Examples
    --------
    >>> model = build_model("unet", width=4)
    >>> sum(p.numel() for p in model.parameters()) > 0
    True
    """
    key = name.lower()
    if key not in MODELS:
        raise ValueError(f"unknown model {name!r}; choose one of {sorted(MODELS)}")
    if num_classes < 1:
        raise ValueError(f"num_classes must be >= 1, got {num_classes}")
    return MODELS[key](num_classes, **kwargs)


__all__ = ["MODELS", "build_model", "UNet", "FCN", "BiSeNet", "Segformer", "SeedUNet"]
