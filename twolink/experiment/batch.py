"""Run many experiment specs: ``twolink batch [SPEC or DIR ...] [--jobs N] [--out-root DIR]``.

Directories expand to their ``*.yaml`` files (sorted). Every spec is validated first; the
valid ones run through `run_experiment` into ``<out_root>/<name>/`` (a name used twice gets
``-2``, ``-3`` ... in spec order), in-process for ``jobs == 1`` or in spawned worker
processes otherwise (`workers.run_in_workers`), after compiling the
numba code once in this process when its cache is cold (`warm_before_workers`). A spec that is
invalid, cannot be built, raises, or fails an expectation is recorded and the batch goes on.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..outputs.report import format_value
from . import registry
from .build import BuildError
from .checks import check_buildable
from .expectations import expectation_counts
from .loader import SpecError, expand_specs, load_spec
from .rundir import OutputDirError
from .warmup import warm_before_workers
from .workers import run_in_workers

__all__ = ["BatchRow", "expand_specs", "run_batch", "format_table", "detail_lines", "exit_code",
           "compare_summaries", "compare_with", "COMPARE_RTOL", "COMPARE_ATOL"]

#: status values: the run passed its expectations / failed one / the spec is invalid or
#: cannot be built or its output directory cannot be used / the run raised.
PASSED, FAILED, INVALID, ERROR = "passed", "failed", "invalid", "error"
_METRICS_WIDTH = 72
#: ``--compare``: a fresh metric matches the reference when |fresh - ref| <= atol + rtol |ref|.
COMPARE_RTOL, COMPARE_ATOL = 1e-6, 1e-9
#: Mismatches listed per spec before "... and N more".
_COMPARE_SHOWN = 5


@dataclass
class BatchRow:
    """One spec's result in a batch (picklable; returned by worker processes)."""

    spec: str
    name: str | None = None
    out_dir: str | None = None
    status: str = ERROR
    outcome: str | None = None
    key_metrics: dict[str, Any] = field(default_factory=dict)
    expectations: int = 0
    expectations_failed: int = 0
    failures: list[str] = field(default_factory=list)
    errors: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    wall_time: float = 0.0
    compared: bool | None = None

    @property
    def ok(self) -> bool:
        return self.status == PASSED


def _run_one(spec_path: str, out_dir: str, kinds: Mapping[str, Any] | None = None,
             log_level: int | None = None) -> BatchRow:
    """Worker: load ``spec_path`` and run it quietly into ``out_dir``.

    ``kinds``: kinds registered at run time in the parent process (`registry.registered`),
    registered here too when this is a fresh worker process; ``log_level``: the parent's level
    of the ``twolink`` logger, given to a worker process's own stderr handler.
    """
    from .runner import key_metrics, run_experiment

    if log_level is not None and multiprocessing.parent_process() is not None:
        _worker_logging(log_level)
    for name, kind in (kinds or {}).items():
        if name not in registry.KINDS:
            registry.register(name, kind)
    row = BatchRow(spec=spec_path, out_dir=out_dir)
    start = time.perf_counter()
    try:
        spec = load_spec(spec_path)
        row.name = spec.name
        check_buildable(spec)
        result = run_experiment(spec, out_dir, quiet=True, spec_path=spec_path)
    except KeyboardInterrupt:
        if multiprocessing.parent_process() is not None:
            # In a worker process: its parent stops it (SIGTERM, see workers.py); leave at once
            # (the run's staging directory has been removed on the way here).
            os._exit(130)
        raise
    except SpecError as err:
        row.status, row.errors = INVALID, [str(p) for p in err.problems]
    except BuildError as err:
        row.status, row.errors = INVALID, [f"{spec_path}: {err.key}: {err.message}"]
    except OutputDirError as err:  # bad input, as for `twolink run` (exit 2)
        row.status, row.errors = INVALID, [str(err)]
    except Exception as err:  # noqa: BLE001 - a batch goes on past any failing run
        row.status = ERROR
        row.errors = [f"{type(err).__name__}: {err}", *traceback.format_exc().rstrip().splitlines()[-6:]]
    else:
        row.outcome = result.outcome
        row.key_metrics = key_metrics(result.summary)
        row.expectations, row.expectations_failed = expectation_counts(result.summary)
        row.failures = list(result.failures)
        row.status = PASSED if result.passed else FAILED
    row.wall_time = time.perf_counter() - start
    return row


def _worker_logging(level: int) -> None:
    logger = logging.getLogger("twolink")
    if not logger.handlers:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("twolink: %(message)s"))
        logger.addHandler(handler)
        logger.propagate = False
    logger.setLevel(level)


def _targets(specs: Sequence[Path], out_root: Path) -> tuple[list[tuple[str, str]], list[BatchRow], dict[str, str]]:
    """(spec path, output dir) of each valid spec, rows for the invalid ones, and a note for
    each spec whose name an earlier spec of the batch already uses (it gets ``<name>-2`` ...)."""
    jobs: list[tuple[str, str]] = []
    invalid: list[BatchRow] = []
    notes: dict[str, str] = {}
    first: dict[str, str] = {}
    taken: set[str] = set()
    for path in specs:
        try:
            spec = load_spec(path)
        except SpecError as err:
            invalid.append(BatchRow(spec=str(path), status=INVALID, errors=[str(p) for p in err.problems]))
            continue
        except Exception as err:  # noqa: BLE001 - a bug must not stop the batch
            invalid.append(BatchRow(spec=str(path), status=ERROR, errors=[f"{type(err).__name__}: {err}"]))
            continue
        name, count = spec.name, 1
        while name in taken:
            count += 1
            name = f"{spec.name}-{count}"
        taken.add(name)
        if count > 1:
            notes[str(path)] = (f"name {spec.name!r} is also the name of {first[spec.name]}; "
                                f"written to {out_root / name} instead")
        first.setdefault(spec.name, str(path))
        jobs.append((str(path), str(out_root / name)))
    return jobs, invalid, notes


def run_batch(
    paths: Iterable[str | os.PathLike[str]],
    out_root: str | os.PathLike[str] = "runs",
    *,
    jobs: int = 1,
    on_result: Callable[[BatchRow], None] | None = None,
) -> list[BatchRow]:
    """Run every spec of ``paths`` (see `expand_specs`); return one row per spec, in spec order.

    ``on_result`` is called with each row as soon as it is known (completion order).
    """
    specs = expand_specs(paths)
    out_root = Path(out_root)
    targets, invalid, notes = _targets(specs, out_root)
    results: dict[str, BatchRow] = {}
    for row in invalid:
        results[row.spec] = row
        if on_result:
            on_result(row)
    if jobs <= 1 or len(targets) <= 1:
        for spec_path, out_dir in targets:
            row = _run_one(spec_path, out_dir)
            results[spec_path] = row
            if on_result:
                on_result(row)
    else:
        workers = min(jobs, len(targets))
        warm_before_workers(workers)  # so that the workers load the compiled code, not each compile it
        kinds, level = registry.registered(), logging.getLogger("twolink").getEffectiveLevel()

        def done(spec_path: Any, row: Any, error: BaseException | None) -> None:
            if error is not None:  # e.g. its worker process died
                row = BatchRow(spec=spec_path, status=ERROR, errors=[f"{type(error).__name__}: {error}"])
            results[spec_path] = row
            if on_result:
                on_result(row)

        # An interrupt stops the workers with SIGTERM, which makes each discard its staging
        # directory (rundir.staging) instead of finishing and replacing a result.
        run_in_workers(_run_one, [(spec_path, (spec_path, out_dir, kinds, level)) for spec_path, out_dir in targets],
                       workers, done)
    rows = [results[str(p)] for p in specs if str(p) in results]
    for row in rows:
        if row.spec in notes:
            row.notes.append(notes[row.spec])
    return rows


def _metrics_text(metrics: dict[str, Any]) -> str:
    return ", ".join(f"{k} {format_value(v, 4)}" for k, v in metrics.items()) or "—"


def detail_lines(row: BatchRow) -> list[str]:
    """``spec: message`` for each failure, error and note of ``row``."""
    return [m if m.startswith(f"{row.spec}:") else f"{row.spec}: {m}"
            for m in [*row.failures, *row.errors, *row.notes]]


def format_table(rows: Sequence[BatchRow]) -> str:
    """Plain-text table: spec, outcome, key metrics, expectations, output directory, wall time;
    then failure details and notes (e.g. a name used twice)."""
    header = ("spec", "status", "outcome", "key metrics", "expect", "output", "wall")
    lines_data = []
    for r in rows:
        if r.status in (PASSED, FAILED):
            expect = (f"{r.expectations - r.expectations_failed}/{r.expectations} pass" if r.expectations else "none")
            if r.compared is not None:
                expect += ", ref ok" if r.compared else ", ref differs"
        else:
            expect = "—"
        metrics = _metrics_text(r.key_metrics)
        if len(metrics) > _METRICS_WIDTH:
            metrics = metrics[: _METRICS_WIDTH - 1] + "…"
        written = r.out_dir if r.status in (PASSED, FAILED) and r.out_dir else "—"
        lines_data.append((r.spec, r.status, r.outcome or "—", metrics, expect, written,
                           f"{r.wall_time:.1f} s" if r.status != INVALID or r.wall_time else "—"))
    widths = [max(len(h), *(len(d[i]) for d in lines_data)) if lines_data else len(h)
              for i, h in enumerate(header)]

    def fmt(cols: Sequence[str]) -> str:
        return "  ".join(c.ljust(w) for c, w in zip(cols, widths)).rstrip()

    out = [fmt(header), fmt(["-" * w for w in widths])]
    out += [fmt(d) for d in lines_data]
    details = [f"  {line}" for r in rows for line in detail_lines(r)]
    counts = {s: sum(r.status == s for r in rows) for s in (PASSED, FAILED, INVALID, ERROR)}
    out.append("")
    out.append(f"{len(rows)} spec(s): " + ", ".join(f"{n} {s}" for s, n in counts.items() if n or s == PASSED)
               + (":" if details else "."))
    out += details
    return "\n".join(out)


def exit_code(rows: Sequence[BatchRow]) -> int:
    """The most severe exit code `twolink run` would give one of the specs.

    2 if any spec is invalid, cannot be built or cannot use its output directory (bad input);
    else 1 if any run failed an expectation or broke; else 0.
    """
    if any(r.status == INVALID for r in rows):
        return 2
    return 0 if all(r.ok for r in rows) else 1


# --------------------------------------------------------------------------- --compare


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _short(spec_hash: Any) -> str:
    """The first 12 hex digits of a spec_hash (``none`` when the summary has none)."""
    return spec_hash[:12] if isinstance(spec_hash, str) and spec_hash else "none"


def compare_summaries(fresh: Mapping[str, Any], ref: Mapping[str, Any], *, rtol: float = COMPARE_RTOL,
                      atol: float = COMPARE_ATOL) -> list[str]:
    """Differences of a fresh run's ``outcome`` and ``metrics`` from a reference summary.

    The two must come from the same resolved spec (``spec_hash``): results of different
    specs are not comparable, so a changed spec is the one difference reported
    (``ref spec changed: <fresh hash> vs <reference hash>``). Numbers match when
    ``|fresh - ref| <= atol + rtol |ref|``; everything else (strings, booleans, None, list
    lengths, mapping keys) must be equal. One line per difference,
    ``metrics.<dotted path>: <fresh> (reference <ref>)``.
    """
    fresh_hash, ref_hash = fresh.get("spec_hash"), ref.get("spec_hash")
    if fresh_hash != ref_hash:
        return [f"ref spec changed: {_short(fresh_hash)} vs {_short(ref_hash)} (spec_hash of this run's resolved "
                "spec vs the reference's; results of different specs are not comparable: regenerate the reference)"]
    out: list[str] = []

    def walk(path: str, a: Any, b: Any) -> None:
        if _is_number(a) and _is_number(b):
            if not abs(float(a) - float(b)) <= atol + rtol * abs(float(b)):
                out.append(f"{path}: {format_value(a, 10)} (reference {format_value(b, 10)}, "
                           f"rtol {rtol:g}, atol {atol:g})")
        elif isinstance(a, Mapping) and isinstance(b, Mapping):
            for key in [*b, *(k for k in a if k not in b)]:
                if key not in a:
                    out.append(f"{path}.{key}: missing (reference {format_value(b[key])})")
                elif key not in b:
                    out.append(f"{path}.{key}: {format_value(a[key])} (not in the reference)")
                else:
                    walk(f"{path}.{key}", a[key], b[key])
        elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
            for i, (x, y) in enumerate(zip(a, b)):
                walk(f"{path}.{i}", x, y)
        elif a != b or type(a) is not type(b) and not (_is_number(a) and _is_number(b)):
            out.append(f"{path}: {format_value(a)} (reference {format_value(b)})")

    walk("outcome", fresh.get("outcome"), ref.get("outcome"))
    walk("metrics", fresh.get("metrics") or {}, ref.get("metrics") or {})
    return out


def compare_with(rows: Sequence[BatchRow], ref_root: str | os.PathLike[str], *, rtol: float = COMPARE_RTOL,
                 atol: float = COMPARE_ATOL) -> None:
    """Compare each run of ``rows`` with ``<ref_root>/<its directory name>/summary.json``.

    A run made from another resolved spec than its reference, whose outcome or metrics
    differ (see `compare_summaries`), or that has no reference, becomes ``failed`` with one
    line per difference naming the metric.
    """
    from ..outputs.dataset import read_json

    ref_root = Path(ref_root)
    for row in rows:
        if row.status not in (PASSED, FAILED) or row.out_dir is None:
            continue
        ref_file = ref_root / Path(row.out_dir).name / "summary.json"
        if not ref_file.is_file():
            lines = [f"compare: no reference {ref_file}"]
        else:
            try:
                fresh, ref = read_json(Path(row.out_dir) / "summary.json"), read_json(ref_file)
                if not isinstance(ref, dict) or not isinstance(fresh, dict):
                    raise ValueError("a summary is not a JSON object")
                lines = [f"compare with {ref_file}: {d}" for d in compare_summaries(fresh, ref, rtol=rtol, atol=atol)]
            except (OSError, ValueError) as err:
                lines = [f"compare: cannot read {ref_file} or the fresh summary: {err}"]
        if len(lines) > _COMPARE_SHOWN:
            lines = [*lines[:_COMPARE_SHOWN], f"compare with {ref_file}: ... and {len(lines) - _COMPARE_SHOWN} more"]
        row.compared = not lines
        if lines:
            row.failures.extend(lines)
            row.status = FAILED
