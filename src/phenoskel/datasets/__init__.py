"""The Scan/Frame data model and loaders for synthetic and real scans.

- :func:`read_scan` / :func:`write_scan`: phenoskel's own scan folders (docs/scan_format.md).
- :func:`read_folder`: a plain real-scan folder (generic or the lab's ``rectified_cam*`` layout).
"""

from phenoskel.datasets.folder import read_folder
from phenoskel.datasets.scan import CLASS_NAMES, Branch, Frame, Scan, VineGroundTruth
from phenoskel.datasets.synthetic import (
    read_dataset_table,
    read_ground_truth,
    read_scan,
    write_dataset_table,
    write_scan,
)

__all__ = [
    "CLASS_NAMES",
    "Branch",
    "Frame",
    "Scan",
    "VineGroundTruth",
    "read_dataset_table",
    "read_folder",
    "read_ground_truth",
    "read_scan",
    "write_dataset_table",
    "write_scan",
]
