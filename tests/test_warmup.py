"""A batch and a map's local pool compile the numba code once, in the parent, before their workers start.

Spies, not timings: the order of the warm-up and the pool's creation is what is tested; that
the markers the cold check looks for are the file names numba really writes is tested
against the session's own cache (warmed by `conftest._compiled_code_ready`).
"""

from __future__ import annotations

from pathlib import Path

import pytest

import twolink.control.laws as laws
import twolink.model.jit as jit
from twolink.experiment import batch, map_run, warmup
from twolink.experiment.warmup import compiled_cache_is_warm, warm_before_workers

from test_batch import SPEC


class _PoolStarted(Exception):
    """Raised by the spy pool: the test has seen what it needs."""


def test_cold_check_reads_numba_index_files(tmp_path: Path) -> None:
    assert not compiled_cache_is_warm(tmp_path / "missing")
    assert not compiled_cache_is_warm(tmp_path)
    sim = tmp_path / "sim_0123"
    sim.mkdir()
    (sim / "compiled.phase_advance-303.py311.nbi").write_bytes(b"")
    assert not compiled_cache_is_warm(tmp_path)  # the torque law is missing
    (tmp_path / "control_4567").mkdir()
    (tmp_path / "control_4567" / "laws._torque_law-159.py311.nbi").write_bytes(b"")
    assert compiled_cache_is_warm(tmp_path)


def test_the_markers_are_what_numba_writes() -> None:
    # the session fixture has compiled or loaded everything into this cache directory
    assert compiled_cache_is_warm(jit.cache_dir())


@pytest.fixture
def warm_up_calls(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    calls: list[str] = []
    monkeypatch.setattr(laws, "warm_up", lambda: calls.append("warm_up"))
    return calls


def test_warms_up_only_a_cold_cache_and_only_for_workers(tmp_path: Path, monkeypatch, warm_up_calls) -> None:
    session_cache = jit.cache_dir()
    monkeypatch.setattr(jit, "cache_dir", lambda: str(tmp_path))
    warm_before_workers(1)
    assert warm_up_calls == []  # in-process runs compile on first use anyway
    warm_before_workers(2)
    assert warm_up_calls == ["warm_up"]
    monkeypatch.setattr(jit, "cache_dir", lambda: session_cache)  # warm
    warm_before_workers(2)
    assert warm_up_calls == ["warm_up"]


def test_a_failing_warm_up_does_not_fail_the_run(tmp_path: Path, monkeypatch) -> None:
    def broken() -> None:
        raise RuntimeError("no compiler today")

    monkeypatch.setattr(jit, "cache_dir", lambda: str(tmp_path))
    monkeypatch.setattr(laws, "warm_up", broken)
    warm_before_workers(2)  # the workers would compile and report it themselves


def _spy_pool(order: list[str]):
    def pool(*args, **kwargs):
        order.append(f"pool of {kwargs['max_workers']}")
        raise _PoolStarted

    return pool


def test_batch_warms_up_before_its_workers(tmp_path: Path, monkeypatch) -> None:
    order: list[str] = []
    monkeypatch.setattr(batch, "warm_before_workers", lambda workers: order.append(f"warm for {workers}"))
    monkeypatch.setattr(batch, "ProcessPoolExecutor", _spy_pool(order))
    for i in (1, 2):
        (tmp_path / f"s{i}.yaml").write_text(SPEC.format(name=f"s{i}", metric="t_end", bound=1.0))
    with pytest.raises(_PoolStarted):
        batch.run_batch([tmp_path], tmp_path / "out", jobs=4)
    assert order == ["warm for 2", "pool of 2"]


def test_map_pool_warms_up_before_its_workers(monkeypatch) -> None:
    order: list[str] = []
    monkeypatch.setattr(warmup, "warm_before_workers", lambda workers: order.append(f"warm for {workers}"))
    monkeypatch.setattr(map_run, "ProcessPoolExecutor", _spy_pool(order))
    with pytest.raises(_PoolStarted):
        map_run.run_points([(0, {}), (1, {}), (2, {})], lambda index, row: None, jobs=2)
    assert order == ["warm for 2", "pool of 2"]
