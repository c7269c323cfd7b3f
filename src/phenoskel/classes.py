"""Class ids of every label map, defined once: the vine classes (Sec. 4.1) and the panicle
classes (Sec. 3.2).

A label map holds one class id per pixel (a cloud one per point, attribute ``class``); the id
is the class's position in :data:`CLASS_NAMES` (vines) or :data:`PANICLE_CLASS_NAMES`
(panicles), 0 being the background in both. The readers, the generators, the segmentation
and the pipelines take their ids from here.

Examples
--------
>>> CLASS_NAMES[CANE], CLASS_IDS["cordon"] == CORDON
('cane', True)
>>> PANICLE_CLASS_NAMES[SEED], PANICLE_CLASS_IDS["label"] == LABEL
('seed', True)
"""

from __future__ import annotations

# Vine scans (Ch. 4 and 5): the six classes of the segmentation network (Sec. 4.1).
CLASS_NAMES: tuple[str, ...] = ("background", "cane", "cordon", "post", "leaf", "sign")
CLASS_IDS: dict[str, int] = {name: index for index, name in enumerate(CLASS_NAMES)}
BACKGROUND: int = CLASS_IDS["background"]
CANE: int = CLASS_IDS["cane"]
CORDON: int = CLASS_IDS["cordon"]
POST: int = CLASS_IDS["post"]
LEAF: int = CLASS_IDS["leaf"]
SIGN: int = CLASS_IDS["sign"]
IGNORE_INDEX: int = 255  # a label-map value excluded from losses and metrics (unlabelled pixels)

# Panicle scans (Ch. 3): what the generator draws; only the seeds are segmented (Sec. 3.3.1).
PANICLE_CLASS_NAMES: tuple[str, ...] = ("background", "seed", "glume", "branch", "stem", "label", "field")
PANICLE_CLASS_IDS: dict[str, int] = {name: index for index, name in enumerate(PANICLE_CLASS_NAMES)}
SEED: int = PANICLE_CLASS_IDS["seed"]
GLUME: int = PANICLE_CLASS_IDS["glume"]
BRANCH: int = PANICLE_CLASS_IDS["branch"]
STEM: int = PANICLE_CLASS_IDS["stem"]
LABEL: int = PANICLE_CLASS_IDS["label"]  # the paper tag with the panicle's number
FIELD: int = PANICLE_CLASS_IDS["field"]  # stalks and leaves of a field background
