"""Markdown report of a run, rendered only from saved data (summary, resolved spec, events).

`render_report` is a pure function of its arguments: the same summary, spec and events give
the same bytes, so ``twolink report RUN_DIR`` reproduces a run's ``report.md`` exactly. The
report therefore shows no wall time, timestamp or git commit (those stay in ``summary.json``),
so a committed report changes only when the code's results or the spec change.

Every number in the report comes from the summary (or the events); the "Compared with the
paper" section states the paper's claims (Section 3) as text and judges them against the
measured values with the criteria of `PAPER_CRITERIA`, which are printed with each verdict.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from .yaml_text import dump_yaml

__all__ = [
    "PAPER_CRITERIA",
    "METRIC_UNITS",
    "paper_comparison",
    "controller_comparison",
    "forces_comparison",
    "ReportParts",
    "default_parts",
    "controller_rows",
    "robot_rows",
    "simulation_rows",
    "analysis_rows",
    "sweep_rows",
    "sweep_section",
    "SweptValue",
    "SPEC_KEY_UNITS",
    "spec_key_unit",
    "flatten_metrics",
    "format_value",
    "markdown_table",
    "render_report",
]

AGREES, DIFFERS, NA = "agrees", "differs", "n.a."

#: Tolerances used to judge the paper's statements (shown in the report next to each verdict).
PAPER_CRITERIA: dict[str, float] = {
    "slide_period_rel_tol": 0.15,  # median interval between slide starts vs orbit period
    "tracking_max_error": 0.1,  # [rad] max tracking error after settling
    "landing_error": 0.05,  # [rad] |landing - take-off angle| mod 2 pi
    "rotation_tol": 0.05,  # [rad] |delta theta - (+-2 pi n)|
    "advance_expected": 0.4,  # [m] the paper's "around 0.4 m"
    "advance_tol": 0.1,  # [m]
    "recovered_tol": 0.05,  # [rad] final distance from the equilibrium
    "takeoff_tracking_error": 0.1,  # [rad] state "quite close to the desired state" at take-off
    "foot_clearance_close": 0.05,  # [m] "the foot comes close to touching the ground"
}

#: Units of known summary metrics (leaf names); unknown metrics get no unit.
METRIC_UNITS: dict[str, str] = {
    "t_end": "s", "x_initial": "m", "x_final": "m", "max_foot_height": "m",
    "min_joint_height": "m", "min_tip_height": "m", "energy_initial": "J", "energy_final": "J",
    "energy_change": "J",
    "tracking_window_start": "s", "tracking_window_end": "s",
    "max_tracking_error_theta1": "rad", "rms_tracking_error_theta1": "rad",
    "max_tracking_error_theta2": "rad", "rms_tracking_error_theta2": "rad",
    "distance_per_cycle": "m", "average_speed": "m/s", "orbit_period": "s", "slide_interval": "s",
    "takeoff_time": "s", "takeoff_L_com": "kg m^2/s", "planned_time_of_flight": "s",
    "planned_delta_theta1": "rad", "min_clearance_foot": "m", "min_clearance_joint": "m",
    "min_clearance_tip": "m", "L_com_drift": "kg m^2/s", "landing_time": "s", "time_of_flight": "s",
    "delta_theta1": "rad", "delta_theta2": "rad", "landing_error_theta1": "rad",
    "landing_error_theta2": "rad", "advance": "m", "final_distance_from_equilibrium": "rad",
    "final_rate_norm": "rad/s", "takeoff_tracking_error": "rad", "leg_rotation": "rad", "excitation_start": "s",
    "t_takeoff": "s", "t_landing": "s", "p_theta1": "kg m^2/s", "geometric_phase": "rad",
    "geometric_phase_quadrature": "rad", "predicted_max_torque": "N m",
    "predicted_clearance": "m", "max_torque_flight": "N m", "flight_time_after_landing": "s",
    "landing_impulse": "N s", "effort": "rad^2/s^3",
    "cone_exit_amplitude": "rad", "negative_fy_amplitude": "rad", "largest_valid_amplitude": "rad",
    "scan_min": "rad", "scan_max": "rad", "amplitude": "rad", "period": "s", "min_cone_margin": "N",
    "min_Fy": "N", "max_Fy": "N", "min_Fx": "N", "max_Fx": "N",
    "total_advance": "m", "distance": "m", "duration": "s", "stride_period": "s", "stride_period_std": "s",
    "stride_period_range": "s", "advance_mean": "m", "advance_std": "m", "advance_range": "m",
    "work_positive": "J", "work_absolute": "J", "max_landing_error": "rad",
    "max_peak_torque": "N m",
}

_ROBOT_UNITS = {"m1": "kg", "m2": "kg", "m3": "kg", "l1": "m", "l2": "m", "g": "m/s^2", "mu_s": "", "mu_d": ""}
#: Units of spec keys by their last part (a swept parameter's axis and row); unknown keys: none.
SPEC_KEY_UNITS: dict[str, str] = {
    **_ROBOT_UNITS, "amplitude": "rad", "phase": "rad", "phi": "rad", "poles": "1/s", "torque": "N m",
    "torque_limit": "N m", "x": "m", "y": "m", "theta1": "rad", "theta2": "rad", "dx": "m/s", "dy": "m/s",
    "dtheta1": "rad/s", "dtheta2": "rad/s", "t_final": "s", "max_step": "s", "sample_rate": "Hz",
    "frame_spacing": "s",
}


def spec_key_unit(key: str) -> str:
    """The unit of a dotted spec key such as ``controller.orbit.amplitude`` ("" when unknown)."""
    return SPEC_KEY_UNITS.get(key.rsplit(".", 1)[-1], "")


class SweptValue(str):
    """Stands for a spec value that a sweep varies: shown as this text, without a unit."""


# --------------------------------------------------------------------------- formatting


def format_value(value: Any, digits: int = 6) -> str:
    """Deterministic short text of a summary value (floats with ``digits`` significant digits)."""
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return str(value)
        text = f"{value:.{digits}g}"
        return "0" if text == "-0" else text
    if isinstance(value, str):
        return value
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{k}: {format_value(v, digits)}" for k, v in value.items()) + "}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(format_value(v, digits) for v in value) + "]"
    return str(value)


def _cell(text: Any) -> str:
    """Text safe inside a markdown table cell."""
    s = text if isinstance(text, str) else format_value(text)
    return s.replace("|", "\\|").replace("\n", " ")


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> list[str]:
    """A markdown table's lines: the header, the rule, one line per row (each cell through `_cell`)."""
    lines = ["| " + " | ".join(_cell(h) for h in header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in rows]
    return lines


def _with_unit(value: Any, unit: str) -> str:
    if isinstance(value, SweptValue):
        return str(value)
    text = format_value(value)
    return f"{text} {unit}" if unit and value is not None else text


def flatten_metrics(metrics: Mapping[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    """Dotted ``(name, value)`` pairs of a nested metrics dict, in key order.

    Nested mappings are expanded (``plan.n``); lists are kept as one value, except lists of
    mappings, which are expanded by index (``orbits.0.min_Fy``).
    """
    out: list[tuple[str, Any]] = []
    for key, value in metrics.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping) and value:
            out += flatten_metrics(value, name + ".")
        elif isinstance(value, list) and value and all(isinstance(v, Mapping) for v in value):
            for i, v in enumerate(value):
                out += flatten_metrics(v, f"{name}.{i}.")
        else:
            out.append((name, value))
    return out


def _unit_of(name: str) -> str:
    leaf = name.rsplit(".", 1)[-1]
    if name.startswith("time_in_mode."):
        return "s"
    return METRIC_UNITS.get(leaf, "")



# --------------------------------------------------------------------------- paper comparison


def _num(value: Any) -> float | None:
    if isinstance(value, bool) or value is None:
        return None
    try:
        f = float(value)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _row(statement: str, measured: str, verdict: str, criterion: str = "") -> tuple[str, str, str, str]:
    return statement, measured, verdict, criterion


def _sliding_rows(m: Mapping[str, Any]) -> list[tuple[str, str, str, str]]:
    c = PAPER_CRITERIA
    rows = []
    count = m.get("slide_count")
    interval, period = _num(m.get("slide_interval")), _num(m.get("orbit_period"))
    if count is None:
        rows.append(_row("The robot slides periodically (the small orbit leaves the friction cone "
                         "once per oscillation)", "no slide data", NA))
    else:
        if interval is not None and period:
            rel = abs(interval - period) / period
            measured = (f"{count} slides; median interval {format_value(interval, 4)} s vs orbit period "
                        f"{format_value(period, 4)} s")
            verdict = AGREES if rel <= c["slide_period_rel_tol"] else DIFFERS
        else:
            measured = f"{count} slide(s)"
            verdict = DIFFERS if count == 0 else NA
        rows.append(_row("The robot slides periodically (the small orbit leaves the friction cone "
                         "once per oscillation)", measured, verdict,
                         f"≥ 2 slides, interval within {c['slide_period_rel_tol']:.0%} of the period"))
    direction = m.get("slide_direction")
    rows.append(_row("It slides in one direction only, +x", f"slide direction: {format_value(direction)}",
                     NA if direction in (None, "none") else AGREES if direction == "+x" else DIFFERS,
                     "all slides in +x"))
    left = m.get("left_ground")
    rows.append(_row("The foot stays on the ground (sliding gait, no flight)",
                     "left the ground" if left else "never left the ground" if left is False else "—",
                     NA if left is None else DIFFERS if left else AGREES, "no flight phase"))
    e1, e2 = _num(m.get("max_tracking_error_theta1")), _num(m.get("max_tracking_error_theta2"))
    start = m.get("tracking_window_start")
    tol = c["tracking_max_error"]
    rows.append(_row(
        "The regulator keeps θ1 and θ2 on track despite the sliding (Fig. 5)",
        f"max error θ1 {format_value(e1, 4)} rad, θ2 {format_value(e2, 4)} rad (t ≥ {format_value(start, 4)} s)",
        NA if e1 is None or e2 is None else AGREES if max(e1, e2) <= tol else DIFFERS,
        f"max error ≤ {tol:g} rad after settling",
    ))
    return rows


def _hopping_rows(m: Mapping[str, Any]) -> list[tuple[str, str, str, str]]:
    c = PAPER_CRITERIA
    rows = []
    if m.get("takeoff_time") is None:
        return [_row("The robot, excited by the regulator, takes off and hops once",
                     "no take-off", DIFFERS)]
    before = m.get("slides_before_takeoff")
    rows.append(_row("Some sliding takes place before take-off", f"{format_value(before)} slide(s) before take-off",
                     NA if before is None else AGREES if before > 0 else DIFFERS, "≥ 1 slide before take-off"))
    err = _num(m.get("takeoff_tracking_error"))
    rows.append(_row("At take-off the state is quite close to the desired state",
                     f"max |θ − θ_ref| at take-off {format_value(err, 4)} rad",
                     NA if err is None else AGREES if err <= c["takeoff_tracking_error"] else DIFFERS,
                     f"≤ {c['takeoff_tracking_error']:g} rad"))
    n = m.get("n")
    d2, d1 = _num(m.get("delta_theta2")), _num(m.get("delta_theta1"))
    tol = c["rotation_tol"]
    rows.append(_row("θ2 changes by −2π in flight (one leg rotation, n = 1)",
                     f"n = {format_value(n)}, Δθ2 = {format_value(d2, 5)} rad (−2π = {-2 * math.pi:.5g})",
                     NA if d2 is None else AGREES if n == 1 and abs(d2 + 2 * math.pi) <= tol else DIFFERS,
                     f"n = 1 and |Δθ2 + 2π| ≤ {tol:g} rad"))
    rows.append(_row("θ1 changes by exactly +2π in flight",
                     f"Δθ1 = {format_value(d1, 5)} rad (2π = {2 * math.pi:.5g})",
                     NA if d1 is None else AGREES if abs(d1 - 2 * math.pi) <= tol else DIFFERS,
                     f"|Δθ1 − 2π| ≤ {tol:g} rad"))
    l1, l2 = _num(m.get("landing_error_theta1")), _num(m.get("landing_error_theta2"))
    rows.append(_row("It lands in the configuration in which it took off",
                     f"landing − take-off (mod 2π): θ1 {format_value(l1, 4)} rad, θ2 {format_value(l2, 4)} rad",
                     NA if l1 is None or l2 is None else AGREES if max(l1, l2) <= c["landing_error"] else DIFFERS,
                     f"both ≤ {c['landing_error']:g} rad"))
    clear = _num(m.get("min_clearance_foot"))
    rows.append(_row("The foot comes close to the ground in flight before the desired orientation is reached",
                     f"lowest foot height in flight {format_value(clear, 4)} m",
                     NA if clear is None else AGREES if clear <= c["foot_clearance_close"] else DIFFERS,
                     f"≤ {c['foot_clearance_close']:g} m"))
    adv = _num(m.get("advance"))
    rows.append(_row("x1 advances a total of around 0.4 m during the cycle",
                     f"advance {format_value(adv, 4)} m",
                     NA if adv is None else
                     AGREES if abs(adv - c["advance_expected"]) <= c["advance_tol"] else DIFFERS,
                     f"{c['advance_expected']:g} ± {c['advance_tol']:g} m"))
    bounces = m.get("bounces_after_landing")
    rows.append(_row("After landing it stays on the ground (the paper shows no second flight)",
                     "—" if bounces is None else
                     f"{bounces} bounce(s), {format_value(m.get('flight_time_after_landing'), 4)} s in the air after landing",
                     NA if bounces is None else AGREES if bounces == 0 else DIFFERS,
                     "no flight after the landing"))
    dist = _num(m.get("final_distance_from_equilibrium"))
    rows.append(_row("It returns to the equilibrium at which it started",
                     f"final distance from the equilibrium {format_value(dist, 4)} rad",
                     NA if dist is None else AGREES if dist <= c["recovered_tol"] else DIFFERS,
                     f"≤ {c['recovered_tol']:g} rad at the end of the run"))
    return rows


def _orbit_rows(m: Mapping[str, Any]) -> list[tuple[str, str, str, str]]:
    orbits = [o for o in (m.get("orbits") or []) if isinstance(o, Mapping)]
    if not orbits:
        return [_row("Figure 4", "no orbits", NA)]
    small = min(orbits, key=lambda o: o.get("amplitude", 0.0))
    large = max(orbits, key=lambda o: o.get("amplitude", 0.0))
    rows = []
    sides = small.get("leaves_cone_sides") or []
    a_s = format_value(small.get("amplitude"), 4)
    rows.append(_row("The small orbit (dashed) leaves the friction cone on the left side (Fx < 0), periodically",
                     f"amplitude {a_s} rad leaves on: {', '.join(sides) if sides else 'no side (stays inside)'}",
                     AGREES if sides == ["left"] else DIFFERS, "leaves the cone, only where Fx < 0"))
    fy = _num(small.get("min_Fy"))
    rows.append(_row("The small orbit only makes the foot slide: Fy stays positive",
                     f"min Fy {format_value(fy, 4)} N at amplitude {a_s} rad",
                     NA if fy is None else AGREES if fy > 0 else DIFFERS, "min Fy > 0"))
    if large is small:
        rows.append(_row("The large orbit (solid) needs Fy < 0 to hold the foot on the ground",
                         "only one amplitude listed", NA))
    else:
        fy = _num(large.get("min_Fy"))
        rows.append(_row("The large orbit (solid) needs Fy < 0 to hold the foot on the ground",
                         f"min Fy {format_value(fy, 4)} N at amplitude {format_value(large.get('amplitude'), 4)} rad",
                         NA if fy is None else AGREES if fy < 0 else DIFFERS, "min Fy < 0"))
    exit_a, neg_a = _num(m.get("cone_exit_amplitude")), _num(m.get("negative_fy_amplitude"))
    rows.append(_row("Between them: the cone is left at a smaller amplitude than Fy turns negative",
                     f"cone exit from {format_value(exit_a, 5)} rad, Fy < 0 from {format_value(neg_a, 5)} rad",
                     NA if exit_a is None or neg_a is None else AGREES if exit_a < neg_a else DIFFERS,
                     "cone_exit_amplitude < negative_fy_amplitude (scan)"))
    return rows


def controller_comparison(summary: Mapping[str, Any]) -> tuple[str, list[tuple[str, str, str, str]]]:
    """The paper's statements about a simulated gait, chosen by the controller type.

    ``regulator``: the sliding gait (Section 3.1, Figures 5-6); ``hop``: the hopping gait
    (Section 3.2, Figures 7-8); any other controller: ``("", [])``.
    """
    m = summary.get("metrics") or {}
    ctype = summary.get("controller")
    if ctype == "regulator":
        return "Section 3.1, Figures 5-6 (sliding gait)", _sliding_rows(m)
    if ctype == "hop":
        return "Section 3.2, Figures 7-8 (hopping gait)", _hopping_rows(m)
    return "", []


def forces_comparison(summary: Mapping[str, Any]) -> tuple[str, list[tuple[str, str, str, str]]]:
    """The paper's statements about the ground force along orbits (Figure 4)."""
    return "Section 3.1-3.2, Figure 4 (constraint forces along orbits)", _orbit_rows(summary.get("metrics") or {})


def paper_comparison(summary: Mapping[str, Any]) -> tuple[str, list[tuple[str, str, str, str]]]:
    """The paper's statements for a saved summary of the shipped kinds and this run's verdicts.

    Returns ``(section, rows)`` with rows ``(statement, measured, verdict, criterion)``;
    verdict is ``agrees``, ``differs`` or ``n.a.``. Empty rows when the paper has no
    statement for the experiment. A convenience over `forces_comparison` and
    `controller_comparison`; the report takes its comparison from the run's kind.
    """
    kind = summary.get("kind")
    if kind == "orbit_forces":
        return forces_comparison(summary)
    if kind == "simulate":
        return controller_comparison(summary)
    return "", []


# --------------------------------------------------------------------------- sections


def controller_rows(summary: Mapping[str, Any], spec: Mapping[str, Any], orbit: bool = True) -> list[tuple[str, str]]:
    """"What was run" rows of the controller (with its orbit, poles and limits when ``orbit``)."""
    rows: list[tuple[str, str]] = []
    c = spec.get("controller") or {}
    ctype = c.get("type", summary.get("controller"))
    rows.append(("controller", str(ctype)))
    if ctype == "constant":
        rows.append(("torque", _with_unit(c.get("torque"), "N m")))
    if ctype in ("regulator", "hop"):
        o = c.get("orbit") or {}
        rows.append(("phi (2θ1 + θ2)", _with_unit(c.get("phi"), "rad")))
        if orbit:
            rows.append(("orbit", f"amplitude {_with_unit(o.get('amplitude'), 'rad')}, "
                                  f"phase {_with_unit(o.get('phase'), 'rad')}"))
            rows.append(("regulator poles", _with_unit(c.get("poles"), "1/s")))
            if c.get("torque_limit") is not None:
                rows.append(("torque limit", _with_unit(c.get("torque_limit"), "N m")))
    if ctype == "hop":
        f = c.get("flight") or {}
        rows.append(("flight", f"n_max {format_value(f.get('n_max'))}, tracker alpha1 "
                               f"{format_value(f.get('alpha1'))}, alpha2 {format_value(f.get('alpha2'))}"))
        smooth = [f"{name} {_with_unit(c.get(name), 's')} ({what})"
                  for name, what in (("recovery_time", "from the landing state to the equilibrium"),
                                     ("excitation_time", "from where an excitation starts onto the orbit"))
                  if c.get(name)]
        if smooth:
            rows.append(("smooth references", "; ".join(smooth)))
    return rows


def robot_rows(summary: Mapping[str, Any], spec: Mapping[str, Any]) -> list[tuple[str, str]]:
    """The "robot" row: masses, lengths, friction and gravity with units."""
    robot = dict(summary.get("robot") or spec.get("robot") or {})
    robot = {k: robot[k] for k in [*_ROBOT_UNITS, *sorted(robot)] if k in robot}
    return [("robot", ", ".join(f"{k} = {_with_unit(v, _ROBOT_UNITS.get(k, ''))}" for k, v in robot.items()))]


def simulation_rows(spec: Mapping[str, Any]) -> list[tuple[str, str]]:
    """The "initial state" and "simulation" (integrator settings) rows."""
    init = spec.get("initial") or {}
    if init.get("equilibrium") and init.get("y"):
        start = (f"the equilibrium pose at x = {format_value(init.get('x'))} m, the foot "
                 f"{_with_unit(init.get('y'), 'm')} above the ground (a drop)")
    elif init.get("equilibrium"):
        start = f"standing equilibrium at x = {format_value(init.get('x'))} m"
    elif init.get("on_orbit"):
        start = f"on the reference orbit at t = 0, foot at rest at x = {format_value(init.get('x'))} m"
    else:
        start = ", ".join(f"{k} = {format_value(init.get(k))}" for k in ("x", "y", "theta1", "theta2"))
    rates = {k: init.get(k) for k in ("dx", "dy", "dtheta1", "dtheta2") if init.get(k)}
    if rates:
        start += "; " + ", ".join(f"{k} = {format_value(v)}" for k, v in rates.items())
    s = spec.get("simulation") or {}
    return [("initial state", start),
            ("simulation", f"t_final {_with_unit(s.get('t_final'), 's')}, {s.get('method')}, rtol "
                           f"{format_value(s.get('rtol'))}, atol {format_value(s.get('atol'))}, max_step "
                           f"{_with_unit(s.get('max_step'), 's')}, {_with_unit(s.get('sample_rate'), 'Hz')}")]


def analysis_rows(spec: Mapping[str, Any]) -> list[tuple[str, str]]:
    """The "amplitudes" and "scan" rows of an orbit-force analysis."""
    a = spec.get("analysis") or {}
    scan = a.get("scan") or {}
    return [("amplitudes", _with_unit(a.get("amplitudes"), "rad")),
            ("scan", f"{format_value(scan.get('steps'))} amplitudes from {format_value(scan.get('min'))} "
                     f"to {format_value(scan.get('max'))} rad")]


def sweep_rows(spec: Mapping[str, Any]) -> list[tuple[str, str]]:
    """The "sweep" row: the swept key and its values."""
    sw = spec.get("sweep") or {}
    unit = spec_key_unit(str(sw.get("parameter", "")))
    return [("sweep", f"{sw.get('parameter')} over {_with_unit(sw.get('values'), unit)}")]


@dataclass(frozen=True)
class ReportParts:
    """What an experiment kind puts into the report (the rest is the same for every kind).

    Attributes
    ----------
    run_rows : sequence of (str, str)
        "What was run" rows between the ``kind`` row and the overrides.
    comparison : (str, rows)
        The paper's section and the statement rows (see `paper_comparison`); ``("", [])``
        when the paper says nothing about the experiment.
    sections : sequence of (title, lines)
        Markdown sections of the kind, after the comparison (e.g. the sweep's points).
    hidden_metrics : frozenset of str
        Top-level metrics left out of the metrics table (shown in a section instead).
    """

    run_rows: Sequence[tuple[str, str]] = ()
    comparison: tuple[str, Sequence[tuple[str, str, str, str]]] = ("", ())
    sections: Sequence[tuple[str, Sequence[str]]] = ()
    hidden_metrics: frozenset[str] = frozenset()


def default_parts(summary: Mapping[str, Any], spec: Mapping[str, Any]) -> ReportParts:
    """The parts of a simulated run: controller, robot and integration rows; the gait's comparison."""
    return ReportParts(run_rows=[*controller_rows(summary, spec), *robot_rows(summary, spec), *simulation_rows(spec)],
                       comparison=controller_comparison(summary))


def _run_rows(summary: Mapping[str, Any], spec: Mapping[str, Any], parts: ReportParts) -> list[tuple[str, str]]:
    rows: list[tuple[str, str]] = [("kind", str(spec.get("kind", summary.get("kind"))))]
    rows += parts.run_rows
    overrides = summary.get("overrides") or []
    rows.append(("overrides", ", ".join(f"`{o}`" for o in overrides) if overrides else "none"))
    if summary.get("spec_path"):
        rows.append(("spec file", f"`{summary['spec_path']}`"))
    rows.append(("spec_hash", f"`{summary.get('spec_hash', '')}`"))
    return rows


def _event_details(detail: Mapping[str, Any]) -> str:
    parts = []
    for key, value in detail.items():
        if key == "direction":
            parts.append(f"slides {'+x' if value == 1 else '-x' if value == -1 else format_value(value)}")
        elif key == "side":
            parts.append(f"cone edge {value}")
        elif key == "impulse":
            parts.append(f"impulse {format_value(value, 4)} N s")
        elif key == "rebound":
            parts.append("rebounds: the foot leaves the ground again at once")
        elif key == "grazing":
            parts.append(f"grazing start: the {value} guard was zero where the phase began and left zero "
                         "away from its crossing (no event there)")
        else:
            parts.append(f"{key} {format_value(value, 4)}")
    return ", ".join(parts)


def _events_section(events: Sequence[Mapping[str, Any]]) -> list[str]:
    rows = []
    for e in events:
        before = e.get("mode_before") or "—"
        after = e.get("mode_after") or "end"
        rows.append((format_value(e.get("t"), 6), e.get("kind", ""), f"{before} → {after}",
                     _event_details(e.get("detail") or {})))
    return markdown_table(["t [s]", "event", "mode before → after", "details"], rows)


def sweep_section(m: Mapping[str, Any], with_reports: bool) -> list[str]:
    """Table of a sweep's points (from its ``points`` metric), linking each point's report."""
    points = m.get("points") or []
    if not points:
        return ["No points."]
    keys = [k for k in points[0] if k not in ("index", "value", "outcome", "dir", "message")]
    order = [k for k in (m.get("point_columns") or []) if k in keys]
    keys = order + [k for k in keys if k not in order]
    header = ["#", "value", "outcome", *[f"{k} [{_unit_of(k)}]" if _unit_of(k) else k for k in keys], "run"]
    rows = []
    for p in points:
        d = p.get("dir") or ""
        link = f"[{d}]({d}/report.md)" if d and with_reports and p.get("outcome") != "build_error" else d
        rows.append([p.get("index"), format_value(p.get("value")), p.get("outcome"),
                     *[format_value(p.get(k), 4) for k in keys], link])
    return markdown_table(header, rows)


# --------------------------------------------------------------------------- report


def render_report(
    summary: Mapping[str, Any],
    spec_dict: Mapping[str, Any],
    events: Sequence[Mapping[str, Any]],
    figures: Sequence[tuple[str, str]],
    parts: ReportParts | None = None,
) -> str:
    """The run's ``report.md`` as text.

    Parameters
    ----------
    summary : mapping
        The run summary as saved in ``summary.json`` (outcome, message, metrics, robot,
        spec_hash, overrides, expectations, provenance, ...).
    spec_dict : mapping
        The resolved spec (``ExperimentSpec.resolved_dict()`` or spec.yaml loaded).
    events : sequence of mapping
        ``events.json`` records (empty for analyses and sweeps).
    figures : sequence of (caption, filename)
        PNGs next to the report, in display order.
    parts : ReportParts, optional
        The experiment kind's rows, comparison and sections (default: `default_parts`).

    Returns
    -------
    str
        Deterministic markdown (ends with a newline).
    """
    if parts is None:
        parts = default_parts(summary, spec_dict)
    name = spec_dict.get("name") or summary.get("name", "run")
    out: list[str] = [f"# {name}", ""]
    description = spec_dict.get("description") or summary.get("description")
    if description and str(description).strip():
        out += [str(description).strip(), ""]

    out += ["## What was run", ""]
    out += markdown_table(["", ""], _run_rows(summary, spec_dict, parts))
    out.append("")

    out += ["## Outcome", ""]
    line = f"**{summary.get('outcome', 'unknown')}**"
    message = summary.get("message") or (summary.get("metrics") or {}).get("message")
    if message:
        line += f" — {message}"
    out += [line, ""]
    if summary.get("outcome_failure"):
        out += [f"**This run failed**: {summary['outcome_failure']}.", ""]
    caught = [w for w in summary.get("warnings") or [] if isinstance(w, Mapping)]
    if caught:
        out += [f"Library warnings during the run ({len(caught)}, also in `summary.json`):", ""]
        out += [f"- {w.get('source')}: {w.get('category')}: {_cell(w.get('message', ''))}" for w in caught]
        out.append("")
    expectations = summary.get("expectations") or []
    failed = [e for e in expectations if not e.get("passed")]
    if expectations:
        enforced = summary.get("expectations_enforced", True)
        out += [f"Expectations: {len(expectations) - len(failed)} of {len(expectations)} passed"
                + ("." if not failed else f"; **{len(failed)} failed**." if enforced else
                   f"; {len(failed)} not met, not enforced: the run has overrides, and the spec's "
                   "expectations are for the spec as written."), ""]

    metrics = summary.get("metrics") or {}
    section, comparison = parts.comparison
    out += ["## Compared with the paper", ""]
    if comparison:
        out += [f"Paper: {section}. Criteria in the last column are this report's tolerances.", ""]
        out += markdown_table(["paper", "this run", "verdict", "criterion"], comparison)
        counts = {v: sum(1 for r in comparison if r[2] == v) for v in (AGREES, DIFFERS, NA)}
        out += ["", f"{counts[AGREES]} agree, {counts[DIFFERS]} differ, {counts[NA]} not applicable."]
    else:
        out.append("The paper makes no statement about this experiment.")
    out.append("")

    for title, lines in parts.sections:
        out += [f"## {title}", ""]
        out += lines
        out.append("")

    if events:
        out += ["## Events", ""]
        out += _events_section(events)
        out.append("")

    out += ["## Metrics", ""]
    skip = parts.hidden_metrics
    rows = [(n, format_value(v), _unit_of(n)) for n, v in flatten_metrics(
        {k: v for k, v in metrics.items() if k not in skip and k != "message"})]
    out += markdown_table(["metric", "value", "unit"], rows) if rows else ["No metrics."]
    out.append("")

    if figures:
        out += ["## Figures", ""]
        for i, (caption, filename) in enumerate(figures, 1):
            out += [f"![{caption}]({filename})", "", f"*Figure {i}: {caption}*", ""]

    out += ["## Expectations", ""]
    if expectations:
        rows = [(e.get("metric"), e.get("condition"), format_value(e.get("value")),
                 "pass" if e.get("passed") else f"**FAIL**: {e.get('message')}") for e in expectations]
        out += markdown_table(["metric", "expected", "value", "result"], rows)
    else:
        out.append("None in the spec.")
    out.append("")

    out += ["## Resolved spec", "", "```yaml", dump_yaml(dict(spec_dict)).rstrip("\n"), "```", ""]

    prov = summary.get("provenance") or {}
    out += ["## Versions", ""]
    rows = [("twolink", format_value(prov.get("twolink"))), ("python", format_value(prov.get("python")))]
    for pkg, version in (prov.get("packages") or {}).items():
        rows.append((pkg, format_value(version)))
    out += markdown_table(["", ""], rows)
    out += ["", "The git commit (and whether the checkout was dirty), the wall time and the "
                "timestamp of the run are in `summary.json` (`provenance`), not here, so that the report "
                "depends only on the code and the spec."]
    return "\n".join(out) + "\n"
