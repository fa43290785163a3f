"""Run a gait map: every grid point through `evaluate_point`, cached, on a pool or a Dask cluster.

``twolink run MAP_SPEC [--jobs N | --scheduler ADDRESS] [--no-cache] [--cache-dir DIR]``

* **Points** come from `twolink.experiment.grid.expand_grid`; a point whose values make an
  invalid spec is a row with outcome ``invalid`` and is not run.
* **Cache.** Each point's row is stored under `point_key` (SHA-256 of its resolved spec
  without name/description/outputs/expect, and of `code_version`: the twolink version and a
  hash of the package's source files, so changed code never reuses old results) in
  ``<cache>/<code version>/<key[:2]>/<key>.json``. ``<cache>`` is ``--cache-dir``, else
  ``$TWOLINK_CACHE_DIR``, else ``$XDG_CACHE_HOME/twolink/points`` (``~/.cache/twolink/points``).
  It lives outside the run directory, which is replaced atomically at the end of a run, so
  an interrupted map keeps the points it finished and a re-run (or a finer grid sharing
  values) computes only the missing ones. Entries are written by this process as results
  arrive (Dask workers need no access to it), each atomically (a temporary file renamed in).
  An entry records its key and code version and a SHA-256 checksum of them with the row,
  and its row must be one `evaluate_point` could make (`points.row_problem`); an entry that
  fails any of these is a miss, recomputed and rewritten, with one warning naming its file
  (what the checksum does and does not prove: ``docs/map.md``). When a code version's
  directory is new, other versions' directories not written to for 30 days, or beyond the 4
  most recently written and not written to for a day, are removed (`prune_point_cache`).
* **Executors.** ``jobs == 1``: in this process; ``jobs > 1``: spawned worker processes
  (`workers.run_in_workers`: stopped within a bound on a signal, gone with this process; the
  numba code compiled once here first when its cache is cold, `warm_before_workers`; a point
  whose worker process dies twice, killed or out of memory, is a row of its own, outcome
  ``integration_failed`` and reason ``worker_process_died``, not cached, and workers that
  keep dying stop the map, `MapError`; a point that runs past twice its
  ``simulation.max_wall_time`` plus a minute, a hang in native code, has its worker killed
  and is such a row too, `point_wall_limit`); a ``scheduler`` address: a ``dask.distributed`` cluster (``pip install 'twolink[dask]'``;
  `map_dask`: a bad address, a server that is not a scheduler, no worker for
  ``no_workers_timeout`` seconds are each one line, `MapError`, within a bound).
  The rows do not depend on the executor; a Dask worker running other code (another code
  version) is refused.
* **Progress** on a terminal (stderr): points done / total, hops so far, time left; nothing
  otherwise.
"""

from __future__ import annotations

import contextvars
import hashlib
import json
import logging
import os
import sys
import tempfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import click

from ..outputs.dataset import read_json
from .grid import GridPoint, MapSpec, key_unit, reproduce_command
from .map_analysis import HOPPED, category, map_metrics
from .map_dask import NO_WORKERS_TIMEOUT, MapError, check_scheduler_address, run_on_dask
from .metrics import MAP_POINT_OUTCOMES
from .points import (MAP_COLUMNS, ROW_FIELDS, WORKER_DIED, code_version, evaluate_point, point_key, prune_point_cache,
                     row_problem, worker_died_row)
from .spec import ExperimentSpec
from .workers import WorkerDied, WorkersKeepDying, run_in_workers

__all__ = ["Execution", "MapError", "MapResult", "NO_WORKERS_TIMEOUT", "PointCache", "check_scheduler_address",
           "current_execution", "default_cache_dir", "execution", "map_figures", "run_grid", "run_map", "run_points",
           "HEAT_METRICS"]

#: Metrics drawn as heat maps over the hopping points (name, unit).
HEAT_METRICS = [(n, MAP_COLUMNS[n][0]) for n in
                ("advance", "min_clearance_foot", "takeoff_tracking_error", "peak_torque")]
#: Metrics drawn over the points of an orbit_forces map.
FORCE_METRICS = [(n, MAP_COLUMNS[n][0]) for n in ("cone_exit_amplitude", "negative_fy_amplitude")]


log = logging.getLogger("twolink")

#: How long to wait for a Dask scheduler to answer: the connection and Dask's handshake.
DASK_CONNECT_TIMEOUT = "10s"


# --------------------------------------------------------------------------- how points run


@dataclass(frozen=True)
class Execution:
    """How a map's points run: ``jobs`` local processes or a Dask ``scheduler`` (given up on
    after ``no_workers_timeout`` seconds without a worker); the cache; whether the point count
    is printed before they start (``announce``)."""

    jobs: int = 1
    scheduler: str | None = None
    no_workers_timeout: float = NO_WORKERS_TIMEOUT
    use_cache: bool = True
    cache_dir: str | None = None
    announce: bool = False


_EXECUTION: contextvars.ContextVar[Execution] = contextvars.ContextVar("twolink_map_execution", default=Execution())


@contextmanager
def execution(**options: Any) -> Iterator[Execution]:
    """Run the maps inside the block with these `Execution` options (``twolink run --jobs ...``)."""
    token = _EXECUTION.set(Execution(**options))
    try:
        yield _EXECUTION.get()
    finally:
        _EXECUTION.reset(token)


def current_execution() -> Execution:
    """The `Execution` options in effect (the defaults outside `execution`)."""
    return _EXECUTION.get()


# --------------------------------------------------------------------------- cache


def default_cache_dir() -> Path:
    """``$TWOLINK_CACHE_DIR``, else ``$XDG_CACHE_HOME/twolink/points``, else ``~/.cache/twolink/points``."""
    if os.environ.get("TWOLINK_CACHE_DIR"):
        return Path(os.environ["TWOLINK_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "twolink" / "points"


#: The fields of a point cache entry.
_ENTRY_FIELDS = frozenset({"key", "code_version", "row", "checksum"})
#: Outcomes a cached row can have (an ``invalid`` point is never run, so never cached).
_CACHED_OUTCOMES = MAP_POINT_OUTCOMES - {"invalid"}


def _checksum(key: str, version: str, row: Mapping[str, Any]) -> str:
    """SHA-256 of an entry's key, code version and row (canonical JSON)."""
    text = json.dumps({"key": key, "code_version": version, "row": row}, sort_keys=True,
                      separators=(",", ":"), ensure_ascii=False, allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


class PointCache:
    """Rows of points by `point_key`, one JSON file each, for one code version.

    An entry is ``{"key", "code_version", "row", "checksum"}``; `get` takes it only when it is
    the entry of the key asked for, of this code version, its row is well formed
    (`points.row_problem`, exactly the fields of `points.ROW_FIELDS`) and the checksum matches.
    Anything else is a miss with one warning naming the file (a missing file: a silent miss).
    """

    def __init__(self, root: str | os.PathLike[str], version: str | None = None) -> None:
        self.version = version or code_version()
        self.root = Path(root) / self.version

    def _path(self, key: str) -> Path:
        return self.root / key[:2] / f"{key}.json"

    def _problem(self, key: str, entry: Any) -> str | None:
        """Why ``entry`` is not a valid entry for ``key`` (None when it is)."""
        if not isinstance(entry, dict):
            return "not a JSON object"
        if set(entry) != _ENTRY_FIELDS:
            return f"its fields are not {', '.join(sorted(_ENTRY_FIELDS))}"
        if entry["key"] != key:
            return "it is the entry of another point (its key differs)"
        if entry["code_version"] != self.version:
            return f"it is of other code ({entry['code_version']!r}, here {self.version})"
        row = entry["row"]
        if not isinstance(row, dict):
            return "row: not a JSON object"
        extra = sorted(str(k) for k in row if k not in ROW_FIELDS)
        problem = f"{extra[0]}: not a field of a row" if extra else row_problem(row, _CACHED_OUTCOMES)
        if problem:
            return f"row.{problem}"
        if entry["checksum"] != _checksum(key, self.version, row):
            return "its checksum does not match its content (damaged or edited)"
        return None

    def get(self, key: str) -> dict[str, Any] | None:
        """The cached row, or None: a missing entry, and (with one warning naming the file) one
        that cannot be read or does not check (see the class docstring)."""
        path = self._path(key)
        try:
            entry = read_json(path)
        except FileNotFoundError:
            return None
        except (OSError, ValueError) as err:
            problem: str | None = f"cannot be read ({type(err).__name__}: {err})"
        else:
            problem = self._problem(key, entry)
        if problem is not None:
            log.warning("%s: point cache entry not used (%s); the point is computed again", path, problem)
            return None
        return entry["row"]

    def put(self, key: str, row: Mapping[str, Any]) -> None:
        """Store a row (atomically: a reader never sees half a file). Unwritable caches are ignored."""
        path = self._path(key)
        entry = {"key": key, "code_version": self.version, "row": dict(row),
                 "checksum": _checksum(key, self.version, row)}
        tmp = None
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".json", dir=path.parent)
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                json.dump(entry, f, sort_keys=True, allow_nan=False)
            os.replace(tmp, path)
            tmp = None
        except OSError:
            return
        finally:
            if tmp is not None:
                with suppress(OSError):
                    os.remove(tmp)


# --------------------------------------------------------------------------- executors


def _local(todo: Sequence[tuple[int, dict[str, Any]]], jobs: int,
           on_result: Callable[[int, dict[str, Any]], None]) -> None:
    if jobs <= 1 or len(todo) <= 1:
        for index, spec in todo:
            on_result(index, evaluate_point(spec))
        return
    from .warmup import warm_before_workers

    workers = min(jobs, len(todo))
    warm_before_workers(workers)  # so that the workers load the compiled code, not each compile it

    def done(index: Any, row: Any, error: BaseException | None) -> None:
        if isinstance(error, WorkersKeepDying):
            raise MapError(f"the map's worker processes keep dying ({error}); the points computed so far are in "
                           "the point cache")
        if isinstance(error, WorkerDied):  # this point's worker died twice: the point fails, the map goes on
            row = worker_died_row(str(error))
        elif error is not None:
            raise error
        on_result(index, row)

    run_in_workers(evaluate_point, [(index, (spec,)) for index, spec in todo], workers, done,
                   task_timeout=point_wall_limit(todo))


#: Seconds a map point's worker process may take beyond twice the spec's ``simulation.max_wall_time``
#: (loading the code, building the point, measuring it) before it is killed.
POINT_WALL_SLACK = 60.0


def point_wall_limit(todo: Sequence[tuple[int, Mapping[str, Any]]]) -> float | None:
    """Seconds a point may run in a worker process: twice the largest ``simulation.max_wall_time``
    plus `POINT_WALL_SLACK`; None (no limit) when a point has none."""
    walls = [(spec.get("simulation") or {}).get("max_wall_time") for _, spec in todo]
    if not walls or any(w is None for w in walls):
        return None
    return 2.0 * max(walls) + POINT_WALL_SLACK


def run_points(todo: Sequence[tuple[int, dict[str, Any]]], on_result: Callable[[int, dict[str, Any]], None], *,
               jobs: int = 1, scheduler: str | None = None, no_workers_timeout: float = NO_WORKERS_TIMEOUT) -> None:
    """Evaluate every ``(index, spec dict)`` and call ``on_result(index, row)`` as each finishes
    (on the Dask ``scheduler`` when one is given, even an empty one: it is refused)."""
    if scheduler is not None:
        run_on_dask(todo, scheduler, on_result, code_version(), connect_timeout=DASK_CONNECT_TIMEOUT,
                    no_workers_timeout=no_workers_timeout)
    else:
        _local(todo, jobs, on_result)


# --------------------------------------------------------------------------- progress


class _Progress:
    """click's progress bar over the points still to compute, on a terminal only."""

    def __init__(self, label: str, todo: int, done: int, total: int, hops: int, enabled: bool) -> None:
        self.done, self.total, self.hops = done, total, hops
        self._bar = None
        if enabled and todo:
            self._bar = click.progressbar(length=todo, label=label, file=sys.stderr, show_eta=True,
                                          show_percent=False, show_pos=False, item_show_func=self._text)
            self._bar.__enter__()

    def _text(self, _: Any) -> str:
        return f"{self.done}/{self.total} points, {self.hops} hop{'s' if self.hops != 1 else ''}"

    def step(self, hopped: bool) -> None:
        self.done += 1
        self.hops += hopped
        if self._bar is not None:
            self._bar.update(1, current_item=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.__exit__(None, None, None)
            self._bar = None


# --------------------------------------------------------------------------- the run


@dataclass
class MapResult:
    """What `run_map` produced: rows in grid order, the summary, failed expectations, counts."""

    out_dir: Path
    rows: list[dict[str, Any]]
    summary: dict[str, Any]
    failures: list[str] = field(default_factory=list)
    computed: int = 0
    cached: int = 0

    @property
    def passed(self) -> bool:
        return not self.failures

    @property
    def outcome(self) -> str:
        return self.summary["outcome"]


def _invalid_row(point: GridPoint) -> dict[str, Any]:
    return {"outcome": "invalid", "reason": point.reason, "message": point.message, **dict.fromkeys(MAP_COLUMNS)}


def compute_rows(
    m: MapSpec, points: Sequence[GridPoint], *, jobs: int = 1, scheduler: str | None = None,
    cache: PointCache | None = None, progress: bool = False, no_workers_timeout: float = NO_WORKERS_TIMEOUT,
) -> tuple[list[dict[str, Any]], int, int]:
    """Rows of every point in grid order, and how many were computed and taken from the cache."""
    rows: dict[int, dict[str, Any]] = {}
    todo: list[tuple[int, dict[str, Any]]] = []
    keys: dict[int, str] = {}
    for p in points:
        if p.spec is None:
            rows[p.index] = _invalid_row(p)
            continue
        spec = p.spec.resolved_dict()
        keys[p.index] = point_key(spec)
        hit = cache.get(keys[p.index]) if cache is not None else None
        if hit is not None:
            rows[p.index] = hit
        else:
            todo.append((p.index, spec))
    cached = len(rows) - sum(1 for p in points if p.spec is None)
    bar = _Progress(m.name, len(todo), len(rows), len(points),
                    sum(1 for r in rows.values() if r["outcome"] == HOPPED), progress)

    def on_result(index: int, row: dict[str, Any]) -> None:
        rows[index] = row
        if cache is not None and row["reason"] != WORKER_DIED:  # a transient fault: computed again next time
            cache.put(keys[index], row)
        bar.step(row["outcome"] == HOPPED)

    try:
        run_points(todo, on_result, jobs=jobs, scheduler=scheduler, no_workers_timeout=no_workers_timeout)
    finally:
        bar.close()
    by_index = {p.index: p for p in points}
    out = []
    for index in sorted(rows):
        out.append({"index": index, **by_index[index].values, **rows[index]})
    return out, len(todo), cached


def run_grid(m: MapSpec, points: Sequence[GridPoint], ex: Execution, *, progress: bool = False,
             ) -> tuple[list[dict[str, Any]], int, int, str]:
    """Rows of the points run as ``ex`` says; also the computed and cached counts and the executor's name."""
    cache = PointCache(ex.cache_dir or default_cache_dir()) if ex.use_cache else None
    if cache is not None:
        prune_point_cache(cache.root.parent, cache.version)  # old code versions' entries, when this one is new
    executor = f"Dask scheduler {ex.scheduler}" if ex.scheduler else f"{ex.jobs} local process{'es' if ex.jobs > 1 else ''}"
    if ex.announce:
        sizes = " x ".join(str(len(v)) for _, v in m.axes)
        click.echo(f"{m.name}: {sizes} = {len(points)} points over {', '.join(m.keys)} on {executor}"
                   + ("" if ex.use_cache else " (cache off)"))
    rows, computed, cached = compute_rows(m, points, jobs=ex.jobs, scheduler=ex.scheduler, cache=cache,
                                          progress=progress, no_workers_timeout=ex.no_workers_timeout)
    return rows, computed, cached, executor


def map_figures(dest: Path, rows: Sequence[Mapping[str, Any]], m: MapSpec) -> list[tuple[str, str]]:
    """Draw ``outcome_map.png`` and (when some point hopped) ``metric_maps.png`` into ``dest``."""
    from ..outputs.figures import save_figure
    from ..outputs.map_figures import metric_maps_figure, outcome_map_figure

    units = {k: key_unit(k) for k in m.keys}
    figures = []
    fig = outcome_map_figure(rows, m.axes, units, title=f"{m.name}: outcome of each point")
    save_figure(fig, dest / "outcome_map.png")
    figures.append((f"Outcome and reason of each of the {len(rows)} points over {m.keys[0]} and {m.keys[1]}",
                    "outcome_map.png"))
    if any(r["outcome"] == HOPPED for r in rows) and m.point_kind == "simulate":
        fig = metric_maps_figure(rows, m.axes, units, HEAT_METRICS, hopped=HOPPED,
                                 title=f"{m.name}: metrics of the hopping points (grey: no hop)")
        save_figure(fig, dest / "metric_maps.png")
        figures.append(("Advance, lowest foot height in flight, take-off tracking error and peak joint torque "
                        "of the hopping points", "metric_maps.png"))
    elif m.point_kind == "orbit_forces":
        fig = metric_maps_figure(rows, m.axes, units, FORCE_METRICS, hopped="completed",
                                 title=f"{m.name}: amplitudes where the orbit force leaves the cone / needs Fy < 0")
        save_figure(fig, dest / "metric_maps.png")
        figures.append(("Smallest orbit amplitude whose ground force leaves the static friction cone, and whose "
                        "force needs Fy < 0 (white: not reached in the scan)", "metric_maps.png"))
    return figures


def map_parts(m: MapSpec, rows: Sequence[Mapping[str, Any]], *, computed: int, cached: int,
              executor: str, overrides: Sequence[str] = ()) -> tuple[dict[str, Any], dict[str, Any]]:
    """The map's metrics (`map_analysis.map_metrics` with the reproduce commands) and the
    further summary entries its report shows (grid, units, counts by category, code version)."""
    by_index = {r["index"]: r for r in rows}
    metrics = map_metrics(rows, m.keys, m.point_kind, m.base.controller.type)

    def command(index: int) -> str:
        r = by_index[index]
        return reproduce_command(m, GridPoint(index, {k: r[k] for k in m.keys}, None), overrides)

    for b in metrics["best"].values():
        b["command"] = command(b["index"])
    if metrics.get("paper_like"):
        metrics["paper_like"]["command"] = command(metrics["paper_like"]["index"])
    counts: dict[str, int] = {}
    for r in rows:
        counts[category(r)] = counts.get(category(r), 0) + 1
    extra = {
        "point_kind": m.point_kind,
        "grid": [{"key": k, "values": v} for k, v in m.axes],
        "units": {k: key_unit(k) for k in m.keys},
        "metric_units": {n: u for n, (u, _) in MAP_COLUMNS.items()},
        "category_counts": dict(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))),
        "points": {"total": len(rows), "computed": computed, "cached": cached,
                   "invalid": sum(1 for r in rows if r["outcome"] == "invalid")},
        "code_version": code_version(), "executor": executor,
    }
    return metrics, extra


def run_map(
    spec: ExperimentSpec, out_dir: str | os.PathLike[str], *, jobs: int = 1, scheduler: str | None = None,
    cache_dir: str | os.PathLike[str] | None = None, use_cache: bool = True, quiet: bool = False,
    spec_path: str | os.PathLike[str] | None = None, overrides: Sequence[str] = (),
    no_workers_timeout: float = NO_WORKERS_TIMEOUT,
) -> MapResult:
    """Run the ``kind: map`` spec into ``out_dir`` (`run_experiment` with these `Execution` options).

    Returns the rows as saved in ``map.parquet`` with the summary and the counts of computed
    and cached points. Raises what `run_experiment` raises, and `MapError`.
    """
    from ..outputs.map_table import read_map_rows
    from .runner import run_experiment

    with execution(jobs=jobs, scheduler=scheduler, no_workers_timeout=no_workers_timeout, use_cache=use_cache,
                   cache_dir=None if cache_dir is None else str(cache_dir), announce=not quiet):
        result = run_experiment(spec, out_dir, quiet=quiet, spec_path=spec_path, overrides=overrides)
    rows, _ = read_map_rows(Path(out_dir) / "map.parquet")
    points = result.summary["points"]
    return MapResult(Path(out_dir), rows, result.summary, list(result.failures), points["computed"], points["cached"])
