"""Small generated vine scans shared by the pipeline and batch tests (4 frames, 204 x 170 or 408 x 340)."""

from __future__ import annotations

import shutil
from pathlib import Path

_CACHE: dict[str, Path] = {}


def tiny_scan_folder(root: Path, *, width: int = 204, height: int = 170) -> Path:
    """Write (once per session and size) a 2-stop slider scan of a generated vine; return a
    copy in ``root``. 408 x 340 gives each ICP a few thousand points: enough for a parallel
    sum whose order depends on thread scheduling to show in the result."""
    key = f"{width}x{height}"
    if key not in _CACHE:
        import tempfile

        from phenoskel.datasets import write_scan
        from phenoskel.synth.rig import SliderRigConfig, scan_vine
        from phenoskel.synth.vines import generate_vine

        scan = scan_vine(generate_vine(seed=5), SliderRigConfig(width=width, height=height, positions=2), seed=5, name="tiny")
        _CACHE[key] = write_scan(scan, Path(tempfile.mkdtemp(prefix="phenoskel_tiny_")) / "tiny", contact_sheet=False)
    target = root / "tiny"
    shutil.copytree(_CACHE[key], target)
    return target
