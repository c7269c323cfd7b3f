"""A tiny generated vine scan shared by the pipeline and batch tests (4 frames, 204 x 170)."""

from __future__ import annotations

import shutil
from pathlib import Path

_CACHE: dict[str, Path] = {}


def tiny_scan_folder(root: Path) -> Path:
    """Write (once per session) a 2-stop slider scan of a generated vine; return a copy in ``root``."""
    if "scan" not in _CACHE:
        import tempfile

        from phenoskel.datasets import write_scan
        from phenoskel.synth.rig import SliderRigConfig, scan_vine
        from phenoskel.synth.vines import generate_vine

        scan = scan_vine(generate_vine(seed=5), SliderRigConfig(width=204, height=170, positions=2), seed=5, name="tiny")
        _CACHE["scan"] = write_scan(scan, Path(tempfile.mkdtemp(prefix="phenoskel_tiny_")) / "tiny", contact_sheet=False)
    target = root / "tiny"
    shutil.copytree(_CACHE["scan"], target)
    return target
