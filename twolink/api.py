"""The Python API: load a spec, run it, open a saved run, as `twolink.load_spec`, `twolink.run`, `twolink.open_run`.

A top-level module beside ``cli.py`` (the command line is a thin layer over it): it uses
the experiment layer's loader and runner, so a run from Python and ``twolink run`` go
through the same code and write the same files. Heavy libraries (pyarrow, matplotlib,
rerun, the simulator) are imported only by the functions that need them.

Examples
--------
>>> import twolink
>>> drop = {"name": "drop", "initial": {"y": 0.3, "theta1": 0.8, "theta2": 1.0},
...         "controller": {"type": "zero"}, "simulation": {"t_final": 0.4}}
>>> result = twolink.run(drop)                 # in memory: nothing is written
>>> result.outcome
'completed'
>>> [e["kind"] for e in result.events][:2]
['start', 'touchdown']
>>> result.trajectory.num_rows == len(result.to_pandas())
True
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping, Sequence
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .experiment.expectations import summary_failures
from .experiment.loader import Problem, SpecError
from .experiment.rundir import RunDirError
from .experiment.spec import ExperimentSpec

if TYPE_CHECKING:
    import pandas
    import pyarrow
    import rerun
    from matplotlib.figure import Figure

    from .experiment.runner import RunResult
    from .model.parameters import RobotParameters

__all__ = ["load_spec", "run", "open_run", "Result", "SpecError", "RunDirError", "run_loaded", "SpecSource"]

#: What `load_spec` accepts: a spec file's path, a mapping of spec keys, or YAML text.
SpecSource = str | os.PathLike[str] | Mapping[str, Any]
_MAPPING_FILE = "<spec>"


def _is_yaml_text(source: str) -> bool:
    """A str with a line break, or a one-line flow mapping, is YAML text; anything else a path."""
    return "\n" in source or source.lstrip().startswith("{")


def load_spec(source: SpecSource, overrides: str | Sequence[str] = ()) -> ExperimentSpec:
    """The validated experiment spec from a file, a mapping or YAML text.

    Checks everything ``twolink validate`` checks (the schema, and that the spec can be
    built, e.g. that its orbit exists and its ``expect`` names metrics the run reports).

    Parameters
    ----------
    source : str, PathLike or Mapping
        A spec file's path; YAML text (a str with a line break, or a one-line ``{...}``
        mapping); or a mapping of spec keys (not modified).
    overrides : str or sequence of str
        ``dotted.key=value`` strings (YAML values), applied in order, validated like the
        spec's own values; a single str is one override.

    Returns
    -------
    ExperimentSpec
        The resolved spec (every default filled in).

    Raises
    ------
    SpecError
        Every problem found; ``str(error)`` is the lines ``twolink validate`` prints
        (``file: key.path: message``; ``<spec>`` names a mapping or YAML text).
    TypeError
        ``overrides`` are not strings: ``("robot.m1", 3)`` is refused with a hint to write
        ``"robot.m1=3"``.

    Examples
    --------
    >>> import twolink
    >>> spec = twolink.load_spec("experiments/hop.yaml", ["controller.orbit.amplitude=0.53"])
    >>> spec.controller.orbit.amplitude
    0.53
    >>> text = "name: demo\\ninitial: {y: 0.3, theta1: 0.8, theta2: 1.0}\\ncontroller: {type: zero}\\n"
    >>> twolink.load_spec(text).simulation.t_final          # the default [s]
    5.0
    >>> twolink.load_spec(text, ["robot.m1=-1"])
    Traceback (most recent call last):
    ...
    twolink.experiment.problems.SpecError: <spec>: robot.m1: must be > 0 (got -1) (from override 'robot.m1=-1')
    """
    from .experiment import loader
    from .model.jit import interpreted

    overrides = loader.normalize_overrides(overrides)
    with interpreted():  # a check: the kernels' Python functions, no numba to load (twolink.model.jit)
        if isinstance(source, Mapping):
            file, spec = _MAPPING_FILE, loader.validate_mapping(source, _MAPPING_FILE, overrides)
        elif isinstance(source, str) and _is_yaml_text(source):
            file = _MAPPING_FILE
            spec = loader.validate_mapping(loader.read_spec_text(source, file), file, overrides)
        elif isinstance(source, (str, os.PathLike)):
            file, spec = str(source), loader.load_spec(source, overrides)
        else:
            raise TypeError(f"a spec is a path, a mapping or YAML text, not {type(source).__name__}")
        _check_buildable(spec, file)
    return spec


def _check_buildable(spec: ExperimentSpec, file: str) -> None:
    """What ``twolink run`` refuses before running, as a `SpecError` naming ``file``."""
    from .experiment.build import BuildError
    from .experiment.checks import check_buildable

    try:
        check_buildable(spec)
    except BuildError as err:
        raise SpecError([Problem(file, err.key, err.message)]) from None


def _spec_path(source: Any) -> str | None:
    """The file a spec came from (recorded in summary.json), or None."""
    if isinstance(source, os.PathLike) or (isinstance(source, str) and not _is_yaml_text(source)):
        return str(source)
    return None


def run(
    spec: ExperimentSpec | SpecSource,
    overrides: str | Sequence[str] = (),
    out: str | os.PathLike[str] | None = None,
    *,
    recording: rerun.RecordingStream | None = None,
) -> Result:
    """Run an experiment and return its `Result`; with ``out`` also write its run directory.

    Parameters
    ----------
    spec : ExperimentSpec, str, PathLike or Mapping
        A loaded spec or anything `load_spec` accepts.
    overrides : str or sequence of str
        ``dotted.key=value`` overrides (recorded in the summary like ``twolink run``'s); a
        single str is one override.
    out : path, optional
        Write the run directory here, exactly as ``twolink run SPEC --out OUT`` does
        (replaced atomically; only an empty directory or one whose every file twolink wrote,
        as its run record shows, is replaced).
        None (the default): write nothing. A kind made of child runs (``sweep``) then
        works in a temporary directory that is removed before this returns.
    recording : rerun.RecordingStream, optional
        Stream the run into this recording while it is computed (a simulate run: after
        each continuous phase), e.g. one connected to a viewer with ``rec.spawn()``.
        The caller owns it (it is flushed, not disconnected).

    Returns
    -------
    Result

    Raises
    ------
    SpecError
        The spec is invalid or cannot be built (nothing is written).
    TypeError
        ``overrides`` are not strings (as `load_spec`).
    twolink.experiment.rundir.OutputDirError
        ``out`` exists and holds something twolink did not write (the message names it).

    Examples
    --------
    >>> import twolink
    >>> result = twolink.run("experiments/drop.yaml", ["simulation.t_final=0.3"])
    >>> result.outcome, result.out_dir is None
    ('completed', True)
    >>> round(result.metrics["t_end"], 6)
    0.3
    """
    from .experiment.loader import normalize_overrides

    overrides = normalize_overrides(overrides)
    if isinstance(spec, ExperimentSpec):
        if overrides:
            spec = load_spec(spec.resolved_dict(), overrides)
        spec_path = None
    else:
        spec_path, spec = _spec_path(spec), load_spec(spec, overrides)
    return run_loaded(spec, out, spec_path=spec_path, overrides=overrides, recording=recording)


def run_loaded(
    spec: ExperimentSpec,
    out: str | os.PathLike[str] | None,
    *,
    spec_path: str | None = None,
    overrides: Sequence[str] = (),
    recording: rerun.RecordingStream | None = None,
    echo: bool = False,
    verbose: bool = False,
) -> Result:
    """`run` for a spec already loaded with its ``overrides`` applied (what ``twolink run`` calls).

    ``spec_path`` and ``overrides`` are only recorded in the summary; ``echo`` shows the
    progress line (on a terminal) and prints the one-line summary, ``verbose`` the events.
    """
    from .experiment import runner
    from .experiment.registry import get_kind

    from .experiment.loader import normalize_overrides

    on_segment = None if recording is None else _Stream(recording, spec)
    how = dict(quiet=not echo, verbose=verbose, spec_path=spec_path, overrides=normalize_overrides(overrides))
    if on_segment is not None:
        how["on_segment"] = on_segment
    if out is None and not getattr(get_kind(spec.kind), "runs_without_directory", False):
        with tempfile.TemporaryDirectory(prefix="twolink-") as tmp:
            done = runner.run_experiment(spec, Path(tmp) / spec.name, **how)
        done.out_dir = None
    else:
        done = runner.run_experiment(spec, out, **how)
    if on_segment is not None:
        on_segment.finish()
    return Result._from_run(done, spec.resolved_dict())


class _Stream:
    """`RunContext.on_segment` feeding a `twolink.outputs.recording.RunLogger` (made at the first piece)."""

    def __init__(self, recording: rerun.RecordingStream, spec: ExperimentSpec) -> None:
        self.recording, self.spec = recording, spec
        self.logger: Any = None

    def __call__(self, piece: Any, params: RobotParameters) -> None:
        if self.logger is None:
            from .outputs.recording import RunLogger

            sim = self.spec.simulation  # the dashes of log_run's: about 50 over the run
            period = max(sim.t_final / 50.0, 5.0 / sim.sample_rate, 1e-6)
            self.logger = RunLogger(self.recording, params, dash_period=period, recording_name=self.spec.name)
        self.logger.log(piece)

    def finish(self) -> None:
        if self.logger is not None:
            self.logger.finish()


def open_run(run_dir: str | os.PathLike[str]) -> Result:
    """Read a saved run directory (``twolink run`` or ``twolink.run(..., out=DIR)``) back into a `Result`.

    Parameters
    ----------
    run_dir : path
        The run directory (holding ``summary.json`` and ``spec.yaml``).

    Returns
    -------
    Result
        The same outcome, metrics, events and trajectory as the run that wrote it.

    Raises
    ------
    RunDirError
        The directory is not a twolink run, a file the run's kind needs is missing or
        damaged, or ``summary.json`` disagrees with ``spec.yaml`` (the message names the file
        and key). The same checks as ``twolink report`` (`twolink.experiment.runner.load_run`).

    Examples
    --------
    >>> import tempfile, twolink
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     ran = twolink.run("experiments/drop.yaml", ["simulation.t_final=0.3"], out=f"{tmp}/drop")
    ...     back = twolink.open_run(f"{tmp}/drop")
    ...     same = back.trajectory.equals(ran.trajectory) and back.metrics == ran.metrics
    >>> same, back.events == ran.events
    (True, True)
    """
    from .experiment.runner import load_run

    saved = load_run(run_dir, allow_no_dataset=True)
    return Result(saved.summary, saved.events, saved.data, saved.spec_dict, saved.run_dir)


class Result:
    """One experiment's result: outcome, metrics, events, trajectory and figures.

    Made by `run` and `open_run` (the same object either way). Units are SI.

    Attributes
    ----------
    summary : dict
        The contents of ``summary.json`` (name, kind, outcome, message, metrics, robot,
        expectations, provenance ...).
    events : list of dict
        The event records of ``events.json`` (``t``, ``kind``, ``mode_before``,
        ``mode_after``, ``state``, ``detail``); empty for kinds without events.
    spec_dict : dict
        The resolved spec (as in ``spec.yaml``).
    out_dir : Path or None
        The run directory, or None for a run kept in memory.
    """

    def __init__(self, summary: dict[str, Any], events: list[dict[str, Any]], data: Any,
                 spec_dict: dict[str, Any], out_dir: Path | None) -> None:
        self.summary, self.events, self._data = summary, events, data
        self.spec_dict, self.out_dir = spec_dict, out_dir

    @classmethod
    def _from_run(cls, done: RunResult, spec_dict: dict[str, Any]) -> Result:
        from .experiment.kinds.base import normalize

        return cls(done.summary, list(done.events), done.data, normalize(spec_dict, sort=False), done.out_dir)

    def __repr__(self) -> str:
        where = "in memory" if self.out_dir is None else str(self.out_dir)
        return f"<twolink.Result {self.name!r} ({self.kind}): {self.outcome}, {where}>"

    @property
    def name(self) -> str:
        """The spec's name."""
        return str(self.summary.get("name"))

    @property
    def kind(self) -> str:
        """The experiment kind (``simulate``, ``orbit_forces``, ``sweep`` ...)."""
        return str(self.summary.get("kind", self.spec_dict.get("kind")))

    @property
    def outcome(self) -> str:
        """How the run ended: ``hopped``, ``slid``, ``completed``, ``fell``, ``no_solution`` ..."""
        return str(self.summary["outcome"])

    @property
    def message(self) -> str:
        """One line on how the run ended."""
        return str(self.summary.get("message") or "")

    @property
    def metrics(self) -> dict[str, Any]:
        """The summary's metrics (e.g. ``advance`` [m], ``takeoff_time`` [s] of a hop)."""
        return self.summary.get("metrics") or {}

    @property
    def failures(self) -> list[str]:
        """Why the run failed (empty when it passed): a broken outcome first (``integration_failed``,
        ``budget_exceeded``, ``chattering`` that ``expect`` does not name), then one message per
        failed ``expect`` check; a run with overrides does not fail on the spec's checks."""
        return summary_failures(self.summary)

    @property
    def passed(self) -> bool:
        """True when the run did not break and every enforced ``expect`` check held."""
        return not self.failures

    @property
    def params(self) -> RobotParameters:
        """The robot parameters of the run."""
        from .model.parameters import RobotParameters

        return RobotParameters(**self.summary["robot"])

    @property
    def spec(self) -> ExperimentSpec:
        """The resolved spec, validated again (raises `SpecError` if it no longer validates)."""
        from .experiment.loader import validate_mapping

        file = _MAPPING_FILE if self.out_dir is None else str(self.out_dir / "spec.yaml")
        return validate_mapping(self.spec_dict, file)

    @property
    def trajectory(self) -> pyarrow.Table | None:
        """The sampled trajectory as a ``pyarrow.Table`` (the columns of ``trajectory.parquet``,
        units in the field metadata); None for kinds without one (``orbit_forces``, ``sweep``)
        and for a saved run written without its dataset."""
        return getattr(self._data, "table", None)

    def _require_trajectory(self, what: str) -> Any:
        if self.trajectory is None:
            why = ("its run directory has no trajectory.parquet (outputs.dataset: false)"
                   if self.kind == "simulate" else f"a run of kind {self.kind} has no trajectory")
            raise ValueError(f"{self.name}: cannot {what}: {why}")
        return self._data

    def to_pandas(self) -> pandas.DataFrame:
        """The trajectory as a ``pandas.DataFrame`` (one row per sample; needs pandas).

        Raises
        ------
        ValueError
            The run has no trajectory (see `trajectory`).
        ImportError
            pandas is not installed (it is not a dependency of twolink).
        """
        data = self._require_trajectory("make a DataFrame")
        try:
            import pandas  # noqa: F401
        except ImportError:
            raise ImportError("Result.to_pandas needs pandas, which twolink does not install: pip install pandas") from None
        return data.table.to_pandas()

    @cached_property
    def figures(self) -> dict[str, Figure]:
        """The report's figures as matplotlib Figures, drawn on first access from the data as saved.

        Keys are the figure files' stems (``configuration``, ``frames``, ``forces_time`` for
        a simulate run); each figure's label (``fig.get_label()``) is its report caption.
        Kinds that only save their figures give the saved PNGs, each shown in a Figure.
        """
        from .experiment.registry import get_kind

        if self._data is None:
            return {}
        kind = get_kind(self.kind)
        draw = getattr(kind, "draw_figures", None)
        if draw is not None:
            drawn = draw(self._data, self.params, self.spec_dict, self.summary)
        else:
            drawn = self._saved_figures(kind)
        out = {}
        for caption, file, fig in drawn:
            fig.set_label(caption)
            out[Path(file).stem] = fig
        return out

    def _saved_figures(self, kind: Any) -> list[tuple[str, str, Any]]:
        """A kind without ``draw_figures``: its PNGs, drawn into a temporary directory and read back."""
        from matplotlib.figure import Figure
        from matplotlib.image import imread

        drawn = []
        with tempfile.TemporaryDirectory(prefix="twolink-figures-") as tmp:
            for caption, file in kind.figures(Path(tmp), self._data, self.params, self.spec_dict, self.summary):
                image = imread(Path(tmp) / file)
                height, width = image.shape[:2]
                fig = Figure(figsize=(width / 120, height / 120), dpi=120)
                ax = fig.add_axes((0, 0, 1, 1))
                ax.imshow(image)
                ax.set_axis_off()
                drawn.append((caption, file, fig))
        return drawn

    def log_to_rerun(self, recording: rerun.RecordingStream) -> None:
        """Log the run into ``recording``, a Rerun stream the caller owns.

        The same entities and default layout as ``recording.rrd``
        (`twolink.outputs.recording.log_run`): show it with ``rr.notebook_show(recording=rec)``,
        a viewer the stream is connected to (``rec.spawn()``), or save it (``rec.save(path)``
        before logging). The stream is flushed, not disconnected.

        Raises
        ------
        ValueError
            The run has no trajectory (see `trajectory`).
        """
        from .outputs.recording import log_run

        data = self._require_trajectory("log to Rerun")
        log_run(recording, data.trajectory, self.params, recording_name=self.name)
