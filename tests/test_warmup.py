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
    def pool(fn, tasks, workers, on_done, **options):
        order.append(f"pool of {workers}")
        raise _PoolStarted

    return pool


def test_batch_warms_up_before_its_workers(tmp_path: Path, monkeypatch) -> None:
    order: list[str] = []
    monkeypatch.setattr(batch, "warm_before_workers", lambda workers: order.append(f"warm for {workers}"))
    monkeypatch.setattr(batch, "run_in_workers", _spy_pool(order))
    for i in (1, 2):
        (tmp_path / f"s{i}.yaml").write_text(SPEC.format(name=f"s{i}", metric="t_end", bound=1.0))
    with pytest.raises(_PoolStarted):
        batch.run_batch([tmp_path], tmp_path / "out", jobs=4)
    assert order == ["warm for 2", "pool of 2"]


def test_map_pool_warms_up_before_its_workers(monkeypatch) -> None:
    order: list[str] = []
    monkeypatch.setattr(warmup, "warm_before_workers", lambda workers: order.append(f"warm for {workers}"))
    monkeypatch.setattr(map_run, "run_in_workers", _spy_pool(order))
    with pytest.raises(_PoolStarted):
        map_run.run_points([(0, {}), (1, {}), (2, {})], lambda index, row: None, jobs=2)
    assert order == ["warm for 2", "pool of 2"]


# --------------------------------------------------------------------------- pruning the caches


def _version_dir(parent: Path, name: str, age_days: float, files=("a/f.py311.nbi", "a/f.py311.1.nbc")) -> Path:
    import os
    import time

    d = parent / name
    for f in files:
        (d / f).parent.mkdir(parents=True, exist_ok=True)
        (d / f).write_bytes(b"x")
    stamp = time.time() - age_days * 86400.0
    for path in [d, *d.rglob("*")]:
        os.utime(path, (stamp, stamp))
    return d


def test_numba_cache_pruning_policy(tmp_path: Path) -> None:
    from twolink.experiment.caches import prune_numba_cache

    current = tmp_path / "0123456789abcdef"
    old = _version_dir(tmp_path, "1111111111111111", 45)
    recent = [_version_dir(tmp_path, f"{i:016x}", i) for i in range(2, 8)]  # 2 ... 7 days old
    busy = [_version_dir(tmp_path, f"{i:016x}", 0.1) for i in range(10, 16)]  # written to today: all stay
    foreign = _version_dir(tmp_path, "2222222222222222", 90, files=("notes.txt",))  # not a numba cache
    unrelated = _version_dir(tmp_path, "my-own-numba-cache", 90)
    removed = prune_numba_cache(current)
    assert sorted(removed) == sorted([old, *recent])  # too old; beyond the 4 most recent, idle for a day
    assert all(d.exists() for d in [*busy, foreign, unrelated])
    assert prune_numba_cache(busy[0]) == []  # an existing directory: nothing to do


def test_numba_cache_pruning_never_removes_the_current_one_nor_fails(tmp_path: Path, monkeypatch) -> None:
    import shutil

    from twolink.experiment import caches

    current = "0123456789abcdef"
    _version_dir(tmp_path, current, 400)
    _version_dir(tmp_path, "1111111111111111", 400)
    assert caches.prune_versions(tmp_path, current, pattern=caches._NUMBA_VERSION,
                                    suffixes=(".nbi", ".nbc")) == [tmp_path / "1111111111111111"]
    assert (tmp_path / current).exists()
    _version_dir(tmp_path, "3333333333333333", 400)

    def refuse(path, *args, **kwargs):
        raise PermissionError(f"read-only: {path}")

    monkeypatch.setattr(shutil, "rmtree", refuse)
    assert caches.prune_numba_cache(tmp_path / "4444444444444444") == []
    assert caches.prune_numba_cache(tmp_path / "missing" / "4444444444444444") == []


def test_point_cache_pruning_when_a_new_code_version_runs(tmp_path: Path) -> None:
    from twolink.experiment.map_run import PointCache
    from twolink.experiment.points import MAP_COLUMNS, prune_point_cache

    files = ("ab/ab12.json",)
    old = _version_dir(tmp_path, "0.1.0+aaaaaaaaaaaaaaaa", 31, files)
    kept = _version_dir(tmp_path, "0.1.0+bbbbbbbbbbbbbbbb", 29, files)
    cache = PointCache(tmp_path, "0.1.0+cccccccccccccccc")
    assert prune_point_cache(tmp_path, cache.version) == [old]
    row = {"outcome": "hopped", "reason": "hopped", "message": "hopped", **dict.fromkeys(MAP_COLUMNS)}
    cache.put("cd34", row)
    _version_dir(tmp_path, "0.1.0+dddddddddddddddd", 60, files)
    assert prune_point_cache(tmp_path, cache.version) == []  # the current version exists: not a new one
    assert kept.exists() and cache.get("cd34") == row


def test_a_map_run_prunes_its_point_cache(tmp_path: Path, monkeypatch) -> None:
    calls = []
    monkeypatch.setattr(map_run, "prune_point_cache", lambda root, version: calls.append((Path(root), version)))
    monkeypatch.setattr(map_run, "compute_rows", lambda *a, **k: ([], 0, 0))
    ex = map_run.Execution(cache_dir=tmp_path)
    map_run.run_grid(type("M", (), {"name": "m", "axes": [], "keys": []})(), [], ex)
    assert calls == [(tmp_path, map_run.code_version())]


def test_a_single_run_prunes_other_versions_numba_caches(tmp_path, monkeypatch: pytest.MonkeyPatch) -> None:
    """`twolink run` (not only batch and map pools) prunes: the first run of new sources removes an
    old version's cache directory that has been idle for a long time."""
    import os

    from twolink.experiment.loader import load_spec
    from twolink.experiment.runner import run_experiment

    current = tmp_path / "numba" / "0123456789abcdef"
    old = tmp_path / "numba" / "fedcba9876543210"
    old.mkdir(parents=True)
    (old / "x.nbi").write_bytes(b"")
    month_ago = 40 * 86400.0
    for path in (old / "x.nbi", old):
        os.utime(path, (os.path.getmtime(path) - month_ago,) * 2)
    monkeypatch.setattr("twolink.model.jit.cache_dir", lambda: str(current))
    run_experiment(load_spec("experiments/forces.yaml"), tmp_path / "out", quiet=True)
    assert not old.exists()
