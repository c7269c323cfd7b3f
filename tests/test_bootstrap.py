"""tools/bootstrap.sh installs the torch that TORCH_SPEC / TORCH_INDEX_URL ask for, from where
they say, and nothing of this machine's pip set-up is assumed (a stand-in python records the
pip calls instead of running them)."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _bootstrap(venv: Path, *, fail_first: str = "", resumes: bool = False, **env: str) -> list[str]:
    """Run the script with ``venv/bin/python`` a stand-in; the pip command lines it ran (less
    the ``pip install --help`` that asks which options this pip has). The stand-in fails the
    first call whose arguments contain ``fail_first``, as a download cut off would; with
    ``resumes`` its pip has the option ``--resume-retries``."""
    log = venv / "calls.txt"
    if not (venv / "bin" / "python").exists():
        (venv / "bin").mkdir(parents=True)
    failed = venv / "failed_once"
    failed.unlink(missing_ok=True)
    (venv / "bin" / "python").write_text(
        f'#!/bin/sh\necho "$*" >> "{log}"\n'
        f'case "$*" in *"{fail_first or "@never@"}"*) [ -f "{failed}" ] || {{ touch "{failed}"; exit 1; }};; esac\n'
        + ('if [ "$*" = "-m pip install --help" ]; then echo "  --resume-retries <n>"; fi\n' if resumes else ""))
    (venv / "bin" / "python").chmod(0o755)
    log.write_text("")
    subprocess.run(["bash", str(ROOT / "tools" / "bootstrap.sh")], cwd=ROOT, capture_output=True, text=True,
                   env={**{k: v for k, v in os.environ.items() if not k.startswith("TORCH_")}, "VENV": str(venv),
                        "PHENOSKEL_RETRY_DELAY": "0", **env},
                   check=True)
    return [c for c in log.read_text().splitlines() if c != "-m pip install --help"]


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


def test_a_failed_install_is_tried_again_and_downloads_resume(tmp_path):
    calls = _bootstrap(tmp_path / "venv", fail_first="-e .[dev]")
    assert calls == ["-m pip install -q --upgrade pip", "-m pip install -q torch==2.13.0",
                     "-m pip install -q -e .[dev]", "-m pip install -q -e .[dev]"]
    calls = _bootstrap(tmp_path / "venv2", resumes=True)  # a pip that resumes a download cut off
    assert calls[1:] == ["-m pip install -q --resume-retries 20 torch==2.13.0", "-m pip install -q --resume-retries 20 -e .[dev]"]
