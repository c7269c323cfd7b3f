"""The Scan/Frame data model and loaders for synthetic and real scans."""

from phenoskel.datasets.scan import CLASS_NAMES, Branch, Frame, Scan, VineGroundTruth

__all__ = ["CLASS_NAMES", "Branch", "Frame", "Scan", "VineGroundTruth"]
