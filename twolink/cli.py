"""Command-line interface: ``twolink validate | show | run``.

Exit codes: 0 success, 1 failure of the run machinery, 2 invalid spec or usage.
User mistakes are reported as one line per problem, never as a traceback.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

import click

from . import __version__
from .experiment.loader import SpecError, dump_resolved_yaml, load_spec
from .experiment.spec import ExperimentSpec

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_INVALID = 2


def _report(error: SpecError) -> None:
    for problem in error.problems:
        click.echo(str(problem), err=True)


def _load_or_exit(ctx: click.Context, spec: str, overrides: tuple[str, ...]) -> ExperimentSpec:
    try:
        return load_spec(spec, overrides)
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


@main.command()
@click.argument("specs", nargs=-1, required=True, metavar="SPEC...")
@click.pass_context
def validate(ctx: click.Context, specs: tuple[str, ...]) -> None:
    """Check spec files; print 'OK <file>' or one line per problem.

    Exits 2 if any spec is invalid, 0 otherwise.
    """
    quiet = ctx.obj.get("quiet", False)
    verbose = ctx.obj.get("verbose", False)
    invalid = False
    for path in specs:
        try:
            spec = load_spec(path)
        except SpecError as error:
            _report(error)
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
    loaded = _load_or_exit(ctx, spec, overrides)
    click.echo(dump_resolved_yaml(loaded), nl=False)


@main.command()
@click.argument("spec")
@click.argument("overrides", nargs=-1, metavar="[OVERRIDES]...")
@click.option(
    "--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
    help="Output directory [default: reports/<name>/].",
)
@click.pass_context
def run(ctx: click.Context, spec: str, overrides: tuple[str, ...], out_dir: Path | None) -> None:
    """Run an experiment and write its outputs.

    OVERRIDES are dotted.key=value with YAML values, e.g. controller.poles=[-4,-4,-4,-4].
    """
    loaded = _load_or_exit(ctx, spec, overrides)
    try:
        runner: Any = importlib.import_module("twolink.experiment.runner")
    except ModuleNotFoundError as exc:
        if exc.name != "twolink.experiment.runner":
            raise
        click.echo("twolink run: the experiment runner (twolink.experiment.runner) "
                   "is not available in this installation yet", err=True)
        ctx.exit(EXIT_FAILED)
    run_experiment = getattr(runner, "run_experiment", None)
    if run_experiment is None:
        click.echo("twolink run: twolink.experiment.runner has no run_experiment()", err=True)
        ctx.exit(EXIT_FAILED)
    target = out_dir if out_dir is not None else Path("reports") / loaded.name
    try:
        run_experiment(
            loaded, target, quiet=ctx.obj.get("quiet", False), verbose=ctx.obj.get("verbose", False)
        )
    except SpecError as error:
        _report(error)
        ctx.exit(EXIT_INVALID)


if __name__ == "__main__":  # pragma: no cover
    main()
