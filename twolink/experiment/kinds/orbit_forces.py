"""``kind: orbit_forces``: the ground force the pinned robot needs along orbits (paper Figure 4).

No simulation: for each ``analysis.amplitudes`` orbit of Eqs. 1-4 the force (Fx, Fy) on the
pinned foot over one period, and a scan over ``analysis.scan`` for the amplitudes where the
force first leaves the static friction cone and first needs Fy < 0. Data file:
``forces.parquet`` (columns amplitude, t, Fx, Fy; ``outputs.dataset``); without it,
``twolink report`` recomputes the curves from the spec. pyarrow and matplotlib are imported
where they are used (``twolink validate`` loads this module without them).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ...control.orbit_forces import FORCE_SAMPLES, amplitude_scan, force_stats
from ...control.stance import orbit_ground_force
from ...control.zero_dynamics import OrbitError, equilibrium, make_orbit
from ...model.parameters import RobotParameters
from ...outputs.report import ReportParts, analysis_rows, controller_rows, forces_comparison, robot_rows
from ..build import BuildError
from ..metrics import ORBIT_FORCE_METRICS
from ..rundir import read_run_file
from ..spec import ExperimentSpec
from .base import BaseKind, Figures, KindResult, RunContext, normalize

__all__ = ["KIND", "OrbitForcesKind", "orbit_curves", "orbit_figures", "FORCE_SAMPLES"]

#: (amplitude [rad], t [s], F [N] of shape (n, 2)) of one orbit.
Curve = tuple[float, np.ndarray, np.ndarray]


def orbit_curves(spec: ExperimentSpec) -> list[Curve]:
    """(amplitude, t, F) of one period of each ``analysis.amplitudes`` orbit (pinned foot)."""
    p = spec.robot.to_parameters()
    phi = spec.controller.phi
    try:
        equilibrium(p, phi)
    except OrbitError as err:
        raise BuildError("controller.phi", str(err)) from None
    curves = []
    for i, a in enumerate(spec.analysis.amplitudes):
        try:
            orbit = make_orbit(p, phi, a, 0.0)
        except OrbitError as err:
            raise BuildError(f"analysis.amplitudes[{i}]", str(err)) from None
        t, F = orbit_ground_force(p, orbit, FORCE_SAMPLES)
        curves.append((float(a), t, F))
    return curves


def _scan(spec: ExperimentSpec) -> tuple[dict[str, Any], dict[str, list]]:
    """`amplitude_scan` over ``analysis.scan``, with the scan's settings in the result."""
    scan = spec.analysis.scan
    amplitudes = np.linspace(scan.min, scan.max, scan.steps)
    result, table = amplitude_scan(spec.robot.to_parameters(), spec.controller.phi, amplitudes)
    return {"scan_min": scan.min, "scan_max": scan.max, "scan_steps": scan.steps, **result}, table


def _write_forces(path: Path, curves: Sequence[Curve]) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = {"amplitude": ("rad", "orbit amplitude"), "t": ("s", "time along the orbit"),
            "Fx": ("N", "horizontal ground force on the pinned foot"),
            "Fy": ("N", "normal ground force on the pinned foot")}
    fields = [pa.field(n, pa.float64(), nullable=False, metadata={"unit": u, "description": d})
              for n, (u, d) in cols.items()]
    a = np.concatenate([np.full(len(t), amp) for amp, t, _ in curves])
    t = np.concatenate([t for _, t, _ in curves])
    F = np.concatenate([F for _, _, F in curves])
    data = {"amplitude": a, "t": t, "Fx": F[:, 0], "Fy": F[:, 1]}
    table = pa.Table.from_arrays([pa.array(data[f.name], pa.float64()) for f in fields], schema=pa.schema(fields))
    pq.write_table(table, str(path))


def _read_forces(path: Path) -> list[Curve]:
    import pyarrow.parquet as pq

    table = pq.read_table(str(path))
    a = table.column("amplitude").to_numpy()
    t, fx, fy = (table.column(n).to_numpy() for n in ("t", "Fx", "Fy"))
    curves = []
    for amp in dict.fromkeys(a.tolist()):
        sel = a == amp
        curves.append((float(amp), t[sel], np.column_stack([fx[sel], fy[sel]])))
    return curves


def orbit_figures(dest: Path, curves: Sequence[Curve], p: RobotParameters) -> Figures:
    """The Figure 4 plot of Fy against Fx for each orbit, into ``dest``."""
    from ...outputs.figures import forces_figure, save_figure

    ordered = sorted(curves, key=lambda c: c[0])
    fig = forces_figure([(f"amplitude {a:g} rad", F[:, 0], F[:, 1]) for a, _, F in ordered], p,
                        title="Constraint force on the foot along orbits (cf. paper Fig. 4)")
    save_figure(fig, dest / "forces.png")
    labels = ", ".join(f"{a:g} rad" for a, _, _ in ordered)
    return [(f"Ground force (Fx, Fy) needed to hold the foot along one period of the orbits of amplitude "
             f"{labels}, with the static friction cone Fy = |Fx|/μs (cf. paper Fig. 4)", "forces.png")]


class OrbitForcesKind(BaseKind):
    """The orbit ground-force analysis of the paper's Figure 4 (pinned foot, no simulation)."""

    name = "orbit_forces"

    def check(self, spec: ExperimentSpec) -> None:
        p = spec.robot.to_parameters()
        try:
            equilibrium(p, spec.controller.phi)
        except OrbitError as err:
            raise BuildError("controller.phi", str(err)) from None
        for i, a in enumerate(spec.analysis.amplitudes):
            try:
                make_orbit(p, spec.controller.phi, a)
            except OrbitError as err:
                raise BuildError(f"analysis.amplitudes[{i}]", str(err)) from None

    def metric_names(self, controller: str) -> frozenset[str]:
        return ORBIT_FORCE_METRICS

    def run(self, spec: ExperimentSpec, dest: Path, ctx: RunContext) -> KindResult:
        p = spec.robot.to_parameters()
        curves = orbit_curves(spec)
        orbits = []
        for a, t, F in curves:
            period = float(t[-1] - t[0])
            orbits.append({"amplitude": a, "period": period, **force_stats(p, F)})
        scan, table = _scan(spec)
        if spec.outputs.dataset:
            _write_forces(dest / "forces.parquet", curves)
        return KindResult("completed", "orbit force analysis (no simulation)", {**scan, "orbits": orbits},
                          p.as_dict(), data=curves, summary_extra={"scan": normalize(table)})

    def load(self, run_dir: Path, spec_dict: Mapping[str, Any], summary: Mapping[str, Any]) -> list[Curve]:
        if (run_dir / "forces.parquet").is_file():
            return read_run_file(run_dir, "forces.parquet", _read_forces)
        return orbit_curves(ExperimentSpec.model_validate(spec_dict))

    def figures(self, dest: Path, data: list[Curve], p: RobotParameters, spec_dict: Mapping[str, Any],
                summary: Mapping[str, Any]) -> Figures:
        return orbit_figures(dest, data, p)

    def report_parts(self, summary: Mapping[str, Any], spec_dict: Mapping[str, Any], data: Any) -> ReportParts:
        rows = [*controller_rows(summary, spec_dict, orbit=False), *robot_rows(summary, spec_dict),
                *analysis_rows(spec_dict)]
        return ReportParts(run_rows=rows, comparison=forces_comparison(summary))

    def key_metrics(self, summary: Mapping[str, Any]) -> Sequence[str]:
        return ["cone_exit_amplitude", "negative_fy_amplitude", "largest_valid_amplitude"]


KIND = OrbitForcesKind()
