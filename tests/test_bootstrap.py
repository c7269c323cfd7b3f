"""tools/bootstrap.sh installs the torch that TORCH_SPEC / TORCH_INDEX_URL ask for, from where
they say, and nothing of this machine's pip set-up is assumed (a stand-in python records the
pip calls instead of running them)."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _bootstrap(venv: Path, **env: str) -> list[str]:
    """Run the script with ``venv/bin/python`` a stand-in; the pip command lines it ran."""
    log = venv / "calls.txt"
    if not (venv / "bin" / "python").exists():
        (venv / "bin").mkdir(parents=True)
        (venv / "bin" / "python").write_text(f'#!/bin/sh\necho "$*" >> "{log}"\n')
        (venv / "bin" / "python").chmod(0o755)
    log.write_text("")
    subprocess.run(["bash", str(ROOT / "tools" / "bootstrap.sh")], cwd=ROOT, capture_output=True, text=True,
                   env={**{k: v for k, v in os.environ.items() if not k.startswith("TORCH_")}, "VENV": str(venv), **env},
                   check=True)
    return log.read_text().splitlines()


def test_torch_spec_and_index_choose_the_torch(tmp_path):
    venv = tmp_path / "venv"
    calls = _bootstrap(venv, TORCH_INDEX_URL="https://download.pytorch.org/whl/cpu")
    assert calls[1] == "-m pip install -q torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu"
    assert calls[2] == "-m pip install -q -e .[dev]"  # phenoskel after torch, from pip's own index
    assert _bootstrap(venv, TORCH_INDEX_URL="https://download.pytorch.org/whl/cpu") == []  # installed: nothing to do
    calls = _bootstrap(venv, TORCH_SPEC="torch>=2.4")  # another torch asked for: installed again
    assert calls[1] == "-m pip install -q torch>=2.4" and "--index-url" not in " ".join(calls)
    calls = _bootstrap(venv, TORCH_SPEC="")  # keep the torch there is
    assert calls == ["-m pip install -q --upgrade pip", "-m pip install -q -e .[dev]"]
