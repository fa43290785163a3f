"""Command-line interface: ``twolink validate | show | run | report | batch``.

Exit codes: 0 success, 1 failure of the run machinery, 2 invalid spec or usage.
User mistakes are reported as one line per problem, never as a traceback.
"""

from __future__ import annotations

import gc
import logging
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from . import __version__

if TYPE_CHECKING:  # each command imports what it needs, so that --help imports no spec machinery
    from .experiment.loader import SpecError
    from .experiment.spec import ExperimentSpec

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_INVALID = 2


class _EchoHandler(logging.Handler):
    """Messages of the ``twolink`` logger (e.g. stale staging directories removed) as stderr lines."""

    def emit(self, record: logging.LogRecord) -> None:
        click.echo(f"twolink: {record.getMessage()}", err=True)


def _configure_logging(quiet: bool, verbose: bool) -> None:
    """``-v``: INFO and up; default: WARNING and up; ``-q``: errors only."""
    logger = logging.getLogger("twolink")
    if not any(isinstance(h, _EchoHandler) for h in logger.handlers):
        logger.addHandler(_EchoHandler())
    logger.propagate = False
    logger.setLevel(logging.ERROR if quiet else logging.INFO if verbose else logging.WARNING)


def _report(error: SpecError) -> None:
    for problem in error.problems:
        click.echo(str(problem), err=True)


def _require_cwd(ctx: click.Context, command: str, paths: list[Any]) -> None:
    """Exit 2 with one line when the current directory was deleted and a relative path needs it.

    ``os.getcwd()`` fails then, and every relative path with it (a raw FileNotFoundError naming
    no path); the directory is named from ``$PWD``, which the shell keeps.
    """
    if all(os.path.isabs(p) for p in paths if p is not None):
        return
    try:
        os.getcwd()
    except FileNotFoundError:
        pwd = os.environ.get("PWD")
        where = f"the current directory {pwd}" if pwd else "the current directory"
        click.echo(f"twolink {command}: {where} no longer exists (deleted); cd to an existing directory "
                   "or give absolute paths", err=True)
        ctx.exit(EXIT_INVALID)


def _load_or_exit(ctx: click.Context, spec: str, overrides: tuple[str, ...]) -> ExperimentSpec:
    from .experiment.loader import SpecError

    try:
        return _load_checked(spec, overrides, interpreted=True)
    except SpecError as error:
        _report(error)
        ctx.exit(EXIT_INVALID)
        raise AssertionError("unreachable")  # pragma: no cover


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, "--version", prog_name="twolink")
@click.option("-q", "--quiet", is_flag=True, help="Print only errors.")
@click.option("-v", "--verbose", is_flag=True, help="Print more detail.")
@click.pass_context
def main(ctx: click.Context, quiet: bool, verbose: bool) -> None:
    """Simulate and control the two-link hopping robot from YAML experiment specs."""
    if quiet and verbose:
        raise click.UsageError("use at most one of --quiet and --verbose")
    ctx.ensure_object(dict)
    ctx.obj["quiet"] = quiet
    ctx.obj["verbose"] = verbose
    _configure_logging(quiet, verbose)


def _load_checked(spec: str, overrides: tuple[str, ...] = (), interpreted: bool = False) -> ExperimentSpec:
    """Load and validate a spec, then check that it can be built (raises SpecError).

    ``interpreted``: the model's kernels run as plain Python (`twolink.model.jit.interpreted`),
    for a check that does not go on to run the spec: the same answer without loading numba.
    """
    from contextlib import nullcontext

    from .experiment.build import BuildError
    from .experiment.checks import check_buildable
    from .experiment.loader import Problem, SpecError, load_spec
    from .model.jit import interpreted as interpreted_kernels

    with interpreted_kernels() if interpreted else nullcontext():
        loaded = load_spec(spec, overrides)
        try:
            check_buildable(loaded)
        except BuildError as err:
            raise SpecError([Problem(spec, err.key, err.message)]) from None
    return loaded


@main.command()
@click.argument("specs", nargs=-1, required=True, metavar="SPEC_OR_DIR...")
@click.pass_context
def validate(ctx: click.Context, specs: tuple[str, ...]) -> None:
    """Check spec files (directories: their *.yaml); print 'OK <file>' or one line per problem.

    Checks everything `twolink run` checks before simulating, e.g. that the orbit exists.
    Exits 2 if any spec is invalid, 0 otherwise.
    """
    from .experiment.loader import SpecError, expand_specs

    quiet = ctx.obj.get("quiet", False)
    verbose = ctx.obj.get("verbose", False)
    _require_cwd(ctx, "validate", list(specs))
    files = [str(p) for p in expand_specs(specs)]
    if not files:
        click.echo(f"twolink validate: no *.yaml specs in {' '.join(specs)}", err=True)
        ctx.exit(EXIT_INVALID)
    invalid = False
    for path in files:
        try:
            spec = _load_checked(path, interpreted=True)
        except SpecError as error:
            _report(error)
            invalid = True
            continue
        except Exception as exc:  # noqa: BLE001 - a bug must not stop the check of the other specs
            click.echo(f"{path}: cannot be checked: {type(exc).__name__}: {exc}", err=True)
            invalid = True
            continue
        if not quiet:
            suffix = f" (spec_hash {spec.spec_hash()})" if verbose else ""
            click.echo(f"OK {path}{suffix}")
    ctx.exit(EXIT_INVALID if invalid else EXIT_OK)


@main.command()
@click.argument("spec")
@click.argument("overrides", nargs=-1, metavar="[OVERRIDES]...")
@click.pass_context
def show(ctx: click.Context, spec: str, overrides: tuple[str, ...]) -> None:
    """Print the resolved spec (defaults filled, overrides applied) as YAML.

    OVERRIDES are dotted.key=value with YAML values, e.g. robot.m1=3.
    """
    from .experiment.loader import dump_resolved_yaml

    _require_cwd(ctx, "show", [spec])
    loaded = _load_or_exit(ctx, spec, overrides)
    click.echo(dump_resolved_yaml(loaded), nl=False)


def _flags(ctx: click.Context, quiet: bool, verbose: bool) -> tuple[bool, bool]:
    """Group-level -q/-v combined with the subcommand's own."""
    quiet = quiet or ctx.obj.get("quiet", False)
    verbose = verbose or ctx.obj.get("verbose", False)
    if quiet and verbose:
        raise click.UsageError("use at most one of --quiet and --verbose")
    _configure_logging(quiet, verbose)
    return quiet, verbose


def _progress_stream() -> Any:
    """stderr when it is a terminal (the batch progress bar goes there), else None."""
    import sys

    return sys.stderr if sys.stderr.isatty() else None


_quiet_option = click.option("-q", "--quiet", "sub_quiet", is_flag=True, help="Print only errors.")
_verbose_option = click.option("-v", "--verbose", "sub_verbose", is_flag=True, help="Print more detail.")


def _interrupt_exit_code(exc: KeyboardInterrupt) -> int:
    """128 + the signal's number when the interrupt came from a signal handler (see experiment.rundir), else 130."""
    import signal

    name = str(exc)
    return 128 + signal.Signals[name].value if name in signal.Signals.__members__ else 130


def _internal_error(command: str, exc: BaseException, verbose: bool) -> None:
    click.echo(f"twolink {command}: error: {type(exc).__name__}: {exc}", err=True)
    if verbose:
        import traceback

        click.echo("".join(traceback.format_exception(exc)), err=True, nl=False)
    else:
        click.echo(f"twolink {command}: run with -v for the traceback", err=True)


@main.command()
@click.argument("spec")
@click.argument("overrides", nargs=-1, metavar="[OVERRIDES]...")
@click.option(
    "--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
    help="Output directory [default: runs/<name>/; with overrides runs/<name>+<hash of the overrides>/].",
)
@click.option("--point", type=click.IntRange(min=0), default=None, metavar="N",
              help="Of a sweep spec, run only point N (from 0) with all its outputs "
              "[default output: runs/<name>-point-N/].")
@click.option("--spawn", is_flag=True, help="Stream the run to a live Rerun viewer (started for it) as it goes.")
@click.option("-j", "--jobs", type=click.IntRange(min=1), default=None,
              help="kind: map: points run in N local worker processes [default: 1, in this process].")
@click.option("--scheduler", metavar="ADDRESS", default=None,
              help="kind: map: run the points on this dask.distributed scheduler (pip install 'twolink[dask]').")
@click.option("--no-workers-timeout", type=click.FloatRange(min=0, min_open=True), default=None, metavar="SECONDS",
              help="With --scheduler: stop when the scheduler has had no worker for this long [default: 30].")
@click.option("--no-cache", is_flag=True, help="kind: map: neither read nor write the point cache.")
@click.option("--cache-dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="kind: map: the point cache [default: $TWOLINK_CACHE_DIR or ~/.cache/twolink/points].")
@_quiet_option
@_verbose_option
@click.pass_context
def run(ctx: click.Context, spec: str, overrides: tuple[str, ...], out_dir: Path | None, point: int | None,
        spawn: bool, jobs: int | None, scheduler: str | None, no_workers_timeout: float | None, no_cache: bool,
        cache_dir: Path | None, sub_quiet: bool, sub_verbose: bool) -> None:
    """Run an experiment and write its outputs.

    OVERRIDES are dotted.key=value with YAML values, e.g. controller.poles=[-4,-4,-4,-4].
    With --spawn the run is also streamed to a Rerun viewer (no viewer or port otherwise).
    A map (kind: map, docs/map.md) runs its points with --jobs or on a Dask --scheduler,
    cached unless --no-cache.
    A run with overrides goes to its own directory and reports the spec's expectations
    without failing on them (they are for the spec as written).

    Exits 0 on success, 1 if an expectation failed or the run broke (outcome
    integration_failed, budget_exceeded or chattering, unless `expect` names it), 2 for a spec
    problem (invalid, or valid but impossible, e.g. an orbit under the ground).
    """
    quiet, verbose = _flags(ctx, sub_quiet, sub_verbose)
    target = out_dir
    from .experiment.build import BuildError
    from .experiment.loader import SpecError
    from .api import run_loaded
    from .experiment.map_run import NO_WORKERS_TIMEOUT, MapError, check_scheduler_address, execution
    from .experiment.rundir import DEFAULT_ROOT, OutputDirError, default_out_dir

    _require_cwd(ctx, "run", [spec, DEFAULT_ROOT if out_dir is None else out_dir, cache_dir])
    map_options = [name for name, given in (("--jobs", jobs is not None), ("--scheduler", scheduler is not None),
                                            ("--no-workers-timeout", no_workers_timeout is not None),
                                            ("--no-cache", no_cache), ("--cache-dir", cache_dir is not None)) if given]
    if jobs is not None and scheduler is not None:
        raise click.UsageError("use at most one of --jobs and --scheduler")
    if no_workers_timeout is not None and scheduler is None:
        raise click.UsageError("--no-workers-timeout: only with --scheduler")
    try:
        loaded = _load_checked(spec, overrides, interpreted=True)  # compiled kernels load in the run, after it forks
        if map_options and loaded.kind != "map":
            raise click.UsageError(f"{', '.join(map_options)}: only for kind: map (this spec is kind: {loaded.kind})")
        if scheduler is not None:
            check_scheduler_address(scheduler)  # before anything runs: one line, exit 2
        name, run_overrides = loaded.name, tuple(overrides)
        if point is not None:  # one point of a sweep, as a run of its own
            from .experiment.kinds.sweep import sweep_point_run

            loaded, made_by = sweep_point_run(loaded, point, spec)
            name, run_overrides = f"{loaded.name}-point-{point}", (*overrides, made_by)
        target = out_dir if out_dir is not None else default_out_dir(name, overrides)
        live = _spawned_recording() if spawn else None
        with execution(jobs=jobs or 1, scheduler=scheduler, use_cache=not no_cache,
                       no_workers_timeout=NO_WORKERS_TIMEOUT if no_workers_timeout is None else no_workers_timeout,
                       cache_dir=None if cache_dir is None else str(cache_dir), announce=not quiet):
            result = run_loaded(loaded, target, spec_path=spec, overrides=run_overrides, recording=live,
                                echo=not quiet, verbose=verbose)
    except click.UsageError:
        raise
    except MapError as error:
        click.echo(f"twolink run: {error}", err=True)
        ctx.exit(EXIT_INVALID)
    except SpecError as error:
        _report(error)
        ctx.exit(EXIT_INVALID)
    except BuildError as error:
        click.echo(f"{spec}: {error.key}: {error.message}", err=True)
        ctx.exit(EXIT_INVALID)
    except OutputDirError as error:
        click.echo(f"twolink run: {error}", err=True)
        ctx.exit(EXIT_INVALID)
    except KeyboardInterrupt as exc:
        where = f"; {target} was left as it was" if target is not None else ""
        click.echo(f"\ntwolink run: interrupted{where}", err=True)
        ctx.exit(_interrupt_exit_code(exc))
    except Exception as exc:  # noqa: BLE001 - the run machinery broke: one message, exit 1
        _internal_error("run", exc, verbose)
        ctx.exit(EXIT_FAILED)
    if quiet:
        for message in result.failures:
            what = "run failed" if message == result.summary.get("outcome_failure") else "expectation failed"
            click.echo(f"{spec}: {what}: {message}", err=True)
    ctx.exit(EXIT_FAILED if result.failures else EXIT_OK)


def _spawned_recording() -> Any:
    """A Rerun stream of its own connected to a newly spawned viewer (``twolink run --spawn``)."""
    import uuid

    import rerun as rr

    rec = rr.RecordingStream("twolink", recording_id=uuid.uuid4(), make_default=False, make_thread_default=False)
    rec.spawn()
    return rec


@main.command()
@click.argument("run_dir", type=click.Path(file_okay=False, path_type=Path))
@_quiet_option
@_verbose_option
@click.pass_context
def report(ctx: click.Context, run_dir: Path, sub_quiet: bool, sub_verbose: bool) -> None:
    """Re-render RUN_DIR's report.md and figures from its saved files, without simulating.

    Uses summary.json, spec.yaml and (by kind) trajectory.parquet + events.json,
    forces.parquet or sweep.json. The report is byte-identical to the run's. spec.yaml is
    validated like a spec file, and a run directory whose files disagree with each other
    (robot, spec_hash, outcome, expectations ...) is refused: exit 2.
    """
    quiet, verbose = _flags(ctx, sub_quiet, sub_verbose)
    _require_cwd(ctx, "report", [run_dir])
    if not run_dir.is_dir():
        click.echo(f"{run_dir}: no such run directory", err=True)
        ctx.exit(EXIT_INVALID)
    from .experiment.rundir import RunDirError
    from .experiment.runner import rerender_report

    try:
        path = rerender_report(run_dir)
    except RunDirError as error:
        click.echo(str(error), err=True)
        ctx.exit(EXIT_INVALID)
    except KeyboardInterrupt as exc:
        click.echo("\ntwolink report: interrupted", err=True)
        ctx.exit(_interrupt_exit_code(exc))
    except Exception as exc:  # noqa: BLE001
        _internal_error("report", exc, verbose)
        ctx.exit(EXIT_FAILED)
    if not quiet:
        click.echo(f"wrote {path}")


@main.command()
@click.argument("specs", nargs=-1, required=True, metavar="SPEC_OR_DIR...")
@click.option("-j", "--jobs", type=click.IntRange(min=1), default=1, show_default=True,
              help="Specs run in parallel (worker processes); 1 runs them in this process.")
@click.option("--out-root", type=click.Path(file_okay=False, path_type=Path), default=Path("runs"),
              show_default=True, help="Each spec writes <out-root>/<name>/ (the committed reference "
              "runs: --out-root reports).")
@click.option("--compare", "compare_root", type=click.Path(file_okay=False, path_type=Path), default=None,
              metavar="DIR", help="Then compare each run's outcome and metrics with DIR/<name>/summary.json "
              "(numbers within rtol 1e-6, atol 1e-9); a difference or a missing reference fails the spec.")
@_quiet_option
@_verbose_option
@click.pass_context
def batch(ctx: click.Context, specs: tuple[str, ...], jobs: int, out_root: Path, compare_root: Path | None,
          sub_quiet: bool, sub_verbose: bool) -> None:
    """Run many specs (directories expand to their *.yaml) and print a results table.

    Goes on past invalid specs, errors and failed expectations. Exits with the most severe
    code `twolink run` would give one of them: 2 if any spec is invalid (or its output
    directory cannot be used), else 1 if any run failed, else 0.
    """
    quiet, verbose = _flags(ctx, sub_quiet, sub_verbose)
    from .experiment.batch import compare_with, detail_lines, exit_code, format_table, run_batch
    from .experiment.loader import expand_specs

    _require_cwd(ctx, "batch", [*specs, out_root, compare_root])
    stream = None if quiet else _progress_stream()
    bar = (click.progressbar(length=len(expand_specs(specs)), label="twolink batch", show_eta=True, show_pos=True,
                             file=stream, item_show_func=lambda spec: spec or "")
           if stream is not None else None)

    def on_result(row: Any) -> None:
        if verbose:
            click.echo(f"{row.status:>7}  {row.spec}  ({row.wall_time:.1f} s)", err=True)
        if bar is not None:
            bar.update(1, f"{row.spec}: {row.status}")

    if not expand_specs(specs):
        click.echo(f"twolink batch: no *.yaml specs in {' '.join(specs)}", err=True)
        ctx.exit(EXIT_INVALID)
    if compare_root is not None:
        if not compare_root.is_dir():
            click.echo(f"twolink batch: --compare {compare_root}: no such directory", err=True)
            ctx.exit(EXIT_INVALID)
        if compare_root.resolve() == out_root.resolve():
            click.echo(f"twolink batch: --compare {compare_root} is the --out-root: the runs would replace "
                       "the references they are compared with", err=True)
            ctx.exit(EXIT_INVALID)
    try:
        if bar is not None:
            bar.render_progress()  # 0/N at once: the first result may take a while
        rows = run_batch(specs, out_root, jobs=jobs, on_result=on_result)
    except KeyboardInterrupt as exc:
        click.echo("\ntwolink batch: interrupted", err=True)
        ctx.exit(_interrupt_exit_code(exc))
    finally:
        if bar is not None:
            bar.render_finish()
    if compare_root is not None:
        compare_with(rows, compare_root)
    code = exit_code(rows)
    if not quiet:
        click.echo(format_table(rows))
    elif code:
        for row in rows:
            for line in detail_lines(row):
                click.echo(line, err=True)
    ctx.exit(code)


#: Environment variables that set how many threads OpenBLAS (numpy's and scipy's BLAS) starts.
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")


def single_threaded_blas(environ: dict[str, str]) -> None:
    """Have OpenBLAS start one thread, unless ``environ`` already says how many.

    The robot's matrices are 2x2 to 4x4: BLAS threads never help them, and OpenBLAS's pool
    (started when numpy is imported, busy-waiting after each call) cost a `twolink run` about
    0.2 s of CPU on a 2-core machine, where the run, its output children and a map's workers
    need both cores. Must run before numpy is imported.
    """
    if not any(name in environ for name in BLAS_THREAD_VARIABLES):
        environ["OPENBLAS_NUM_THREADS"] = "1"


def console() -> None:
    """The ``twolink`` console script: `main` in a process of its own.

    Sets single-threaded BLAS (`single_threaded_blas`) and, on the way out, moves every object
    left to the permanent generation of the garbage collector (``gc.freeze``): the interpreter's
    exit then frees them without first searching them for cycles, which took about 0.15 s after
    a run (numba's, pydantic's and numpy's objects). atexit handlers and buffered output are
    flushed as usual.
    """
    single_threaded_blas(os.environ)
    try:
        main()
    finally:
        gc.freeze()


if __name__ == "__main__":  # pragma: no cover
    console()
