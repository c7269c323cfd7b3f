"""Segmentation networks: every model keeps the input size, also for odd sizes."""

import pytest
import torch

from phenoskel.segmentation.models import MODELS, build_model

SMALL = {"unet": {"width": 4, "depth": 3}, "fcn": {"width": 4}, "bisenet": {"width": 4}, "segformer": {"width": 8}, "seed_unet": {"width": 4, "depth": 2}}


@pytest.mark.parametrize("name", sorted(MODELS))
@pytest.mark.parametrize("size", [(37, 53), (64, 64), (1, 1), (33, 17)])
def test_forward_keeps_input_size(name, size):
    model = build_model(name, num_classes=6, **SMALL[name]).eval()
    with torch.no_grad():
        out = model(torch.randn(2, 3, *size))
    assert out.shape == (2, 6, *size)
    assert torch.isfinite(out).all()


@pytest.mark.parametrize("name", sorted(MODELS))
def test_backward_reaches_every_parameter(name):
    model = build_model(name, num_classes=3, **SMALL[name]).train()
    model(torch.randn(2, 3, 40, 40)).sum().backward()
    missing = [n for n, p in model.named_parameters() if p.grad is None]
    assert missing == []


def test_unknown_model_name_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown model 'resnet'.*unet"):
        build_model("resnet")


def test_build_model_is_case_insensitive_and_checks_num_classes():
    assert isinstance(build_model("UNet", width=2, depth=1), MODELS["unet"])
    with pytest.raises(ValueError, match="num_classes"):
        build_model("unet", num_classes=0)


def test_unet_rejects_zero_depth():
    with pytest.raises(ValueError, match="depth"):
        build_model("unet", depth=0)
