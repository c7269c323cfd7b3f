"""Low-data cane segmentation (thesis Ch. 4).

One flat module per step, in the order of the chapter:

- ``models``    UNet, FCN, BiSeNet-style and Segformer-style networks in plain torch (Sec. 4.3.1)
- ``data``      labelled-image folders, the 70/20/10 split by vine, training crops (Sec. 4.2, 4.3.1)
- ``augment``   rotation, random resize, cutout, photometric jitter (Sec. 4.3.2)
- ``train``     from-scratch training with class-imbalance handling, checkpoints, resume
- ``infer``     overlapping-tile inference on full-resolution images
- ``metrics``   per-class precision / recall / F1 and macro-F1 (Table 4.1), confusion matrix
- ``dilation``  dilation for precision: skeleton, dilate by k px, intersect (Sec. 4.4)

Class ids of every label map (:mod:`phenoskel.classes`): 0 background, 1 cane, 2 cordon,
3 post, 4 leaf, 5 sign.
"""

from pathlib import Path

from phenoskel.classes import BACKGROUND, CANE, CLASS_IDS, CLASS_NAMES, CORDON, IGNORE_INDEX, LEAF, POST, SIGN  # noqa: F401

# The small UNet shipped with the package (trained on generated vines, docs/segmentation.md).
DEFAULT_CHECKPOINT = Path(__file__).resolve().parent.parent / "data" / "unet_vine.pt"
