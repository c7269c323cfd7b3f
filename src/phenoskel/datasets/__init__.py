"""The Scan/Frame data model and loaders for synthetic and real scans.

- :func:`read_scan` / :func:`write_scan`: phenoskel's own scan folders (docs/scan_format.md),
  vine or panicle (:func:`scan_kind`).
- :func:`read_folder`: a plain real-scan folder (generic or the lab's ``rectified_cam*`` layout).
- :func:`read_panicle_folder`: a plain real sorghum panicle folder (stereo images, depth or
  disparity, poses, intrinsics, optional seed labels).
"""

from phenoskel.datasets.folder import read_folder, read_panicle_folder
from phenoskel.datasets.scan import (
    CLASS_NAMES,
    PANICLE_CLASS_NAMES,
    Branch,
    Frame,
    PanicleGroundTruth,
    Scan,
    VineGroundTruth,
)
from phenoskel.datasets.synthetic import (
    ScanWriter,
    read_dataset_table,
    read_ground_truth,
    read_panicle_truth,
    read_scan,
    scan_kind,
    write_dataset_table,
    write_scan,
)

__all__ = [
    "CLASS_NAMES",
    "PANICLE_CLASS_NAMES",
    "Branch",
    "Frame",
    "PanicleGroundTruth",
    "Scan",
    "ScanWriter",
    "VineGroundTruth",
    "read_dataset_table",
    "read_folder",
    "read_ground_truth",
    "read_panicle_folder",
    "read_panicle_truth",
    "read_scan",
    "scan_kind",
    "write_dataset_table",
    "write_scan",
]
