"""Fuzz every reader with garbage, mutated and structured-but-wrong files (hypothesis).

Only ``ValueError`` / ``OSError`` naming the file may escape a reader. This is the short
run (about 50 cases per reader); ``benchmarks/fuzz_readers.py --examples N`` is the long one.
"""

from __future__ import annotations

import pytest

pytest.importorskip("hypothesis")

from hypothesis import HealthCheck, Phase, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from _fuzz_cases import READERS, cases, run_case  # noqa: E402


@pytest.mark.parametrize("name", sorted(READERS))
def test_reader_raises_only_documented_errors_naming_the_file(name):
    reader = READERS[name]
    if not reader.available():
        pytest.skip(f"{name}: optional dependency not installed")
    strategy = cases(reader)

    @settings(max_examples=50, deadline=None, database=None, phases=[Phase.explicit, Phase.generate, Phase.shrink],
              suppress_health_check=list(HealthCheck))
    @given(st.data())
    def check(data):
        failure = run_case(reader, data.draw(strategy))
        assert failure is None, failure

    check()
