"""Thread counts of torch and numba (phenoskel.threads)."""

from __future__ import annotations

import numba
import pytest
import torch

from phenoskel import threads


@pytest.fixture
def restore_threads():
    before = torch.get_num_threads(), numba.get_num_threads()
    yield
    torch.set_num_threads(before[0])
    numba.set_num_threads(before[1])


def test_batch_workers_share_the_cores(monkeypatch, restore_threads):
    monkeypatch.setattr(threads.os, "cpu_count", lambda: 4)
    assert [threads.share_cores(w) for w in (1, 2, 3, 8)] == [4, 2, 1, 1]
    assert torch.get_num_threads() == 1 and numba.get_num_threads() == 1
    monkeypatch.setattr(threads.os, "cpu_count", lambda: None)  # unknown: one thread
    assert threads.share_cores(2) == 1


def test_set_threads_caps_numba_at_its_pool_and_refuses_zero(restore_threads):
    threads.set_threads(64)
    assert torch.get_num_threads() == 64 and numba.get_num_threads() == numba.config.NUMBA_NUM_THREADS
    with pytest.raises(ValueError, match="threads must be >= 1"):
        threads.set_threads(0)


def test_sorghum_run_refuses_a_thread_count_below_one(tmp_path):
    from typer.testing import CliRunner

    from phenoskel.cli import app

    result = CliRunner().invoke(app, ["sorghum", "run", str(tmp_path), "--out", str(tmp_path / "o"), "--threads", "0"])
    assert result.exit_code == 2 and "threads must be >= 1" in result.output, result.output
    assert not (tmp_path / "o").exists()
