"""The sections a gait run adds to its ``report.md`` (the runner renders the rest).

From the gait's saved data (``summary.json``'s metrics, ``gait.json``, the spec's
``controller.gait``): the per-hop table, the gait metrics, the take-offs with the windows of
p_theta1 T in which Eq. 6 has its solutions, the return map's fixed point, eigenvalues and
perturbed starts, and the search over amplitudes and rejoin phases.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from .report import format_value, markdown_table

__all__ = ["gait_sections"]


def gait_sections(metrics: Mapping[str, Any], gait: Mapping[str, Any],
                  gait_spec: Mapping[str, Any]) -> list[tuple[str, list[str]]]:
    """The gait's own report sections, ``(title, markdown lines)``, from the summary's ``metrics``,
    ``gait.json`` (``gait``) and the spec's ``controller.gait`` (``gait_spec``)."""
    sections = [("Per-hop table", _hop_section(metrics.get("hop_table") or [])),
                ("Gait metrics", _gait_section(metrics)),
                ("Take-offs and the drift cancellation (Eq. 6)", _takeoff_section(gait)),
                ("Return map", _return_map_section(gait.get("return_map")))]
    if gait.get("search") is not None:
        sections.append(("Search for the gait over amplitudes and rejoin phases",
                         _search_section(gait["search"], gait_spec)))
    return sections


def _fv(v: Any, digits: int = 4) -> str:
    return format_value(v, digits)


def _hop_section(hops: Sequence[Mapping[str, Any]]) -> list[str]:
    if not hops:
        return ["No hop was completed."]
    rows = [[h["index"], _fv(h["t_takeoff"], 6), _fv(h["t_landing"], 6), h["n"], _fv(h["flight_time"]),
             _fv(h["cycle_time"]), _fv(h["advance"]), _fv(h["landing_error_theta1"], 3),
             _fv(h["landing_error_theta2"], 3), _fv(h["min_clearance_foot"]), _fv(h["min_clearance_joint"]),
             _fv(h["min_clearance_tip"]), _fv(h["peak_torque"]), _fv(h["work_positive"]), _fv(h["work_absolute"])]
            for h in hops]
    header = ["hop", "take-off [s]", "landing [s]", "n", "flight [s]", "cycle [s]", "advance [m]",
              "landing err θ1 [rad]", "landing err θ2 [rad]", "min foot [m]", "min joint [m]", "min tip [m]",
              "peak |u| [N m]", "W+ [J]", "|W| [J]"]
    return ["A hop's cycle runs from the previous landing (the start of the run for hop 1) to its own landing; "
            "the landing error is |θ(landing) − θ(take-off)| mod 2π; the minimum foot clearance is its lowest "
            "interior minimum in flight (— when it has none); W+ and |W| integrate the positive part and the "
            "absolute value of the joint power u dθ2/dt over the cycle.", "", *markdown_table(header, rows)]


def _gait_section(m: Mapping[str, Any]) -> list[str]:
    rows = [("hops completed", f"{m.get('hops_completed')} of {m.get('hops_requested')}"),
            ("total advance (sum of the per-hop advances)", f"{_fv(m.get('total_advance'), 6)} m"),
            ("distance, first to last landing", f"{_fv(m.get('distance'), 6)} m"),
            ("duration, first to last landing", f"{_fv(m.get('duration'), 6)} s"),
            ("average forward speed", f"{_fv(m.get('average_speed'), 6)} m/s"),
            ("stride period (mean cycle time, hops 2..K)", f"{_fv(m.get('stride_period'), 6)} s"),
            ("stride period std / range", f"{_fv(m.get('stride_period_std'), 3)} s / {_fv(m.get('stride_period_range'), 3)} s"),
            ("advance per hop mean (hops 2..K)", f"{_fv(m.get('advance_mean'), 6)} m"),
            ("advance std / range", f"{_fv(m.get('advance_std'), 3)} m / {_fv(m.get('advance_range'), 3)} m"),
            ("joint work W+ / |W| (hops 2..K)", f"{_fv(m.get('work_positive'), 6)} J / {_fv(m.get('work_absolute'), 6)} J"),
            ("cost of transport W+ / (m g |d|)", _fv(m.get("cost_of_transport"), 6)),
            ("cost of transport, absolute work |W| / (m g |d|)", _fv(m.get("cost_of_transport_absolute"), 6))]
    return ["Averages run over the steady cycles, from the first landing to the last (the first cycle starts "
            "from the initial state and is left out); d is the foot's advance over that window, m g the weight.",
            "", *markdown_table(["", ""], rows)]


def _takeoff_section(g: Mapping[str, Any]) -> list[str]:
    tos = g.get("takeoffs") or []
    if not tos:
        return ["No take-off."]
    rows = [[t.get("hop") or "—", _fv(t["t"], 6), t["from"], _fv(t["p_theta1"]), _fv(t["time_of_flight"]),
             _fv(t["p_theta1_T"]), t["n"] if t["n"] is not None else "none (failed)"] for t in tos]
    windows = g.get("drift_windows") or []
    signs = {math.copysign(1.0, t["p_theta1_T"]) for t in tos if t["p_theta1_T"]}
    side = signs.pop() if len(signs) == 1 else None  # the take-offs' side of p_theta1 T = 0, if one
    shown = [w for w in windows if side is None or math.copysign(1.0, w["dynamic_phase"]) == side][:8]
    wrows = [[w["n"], w["j"], _fv(w["dynamic_phase"]), f"{_fv(w['pT_min'])} … {_fv(w['pT_max'])}"] for w in shown]
    where_shown = ("nearest p_θ1 T = 0" if side is None else
                   f"nearest p_θ1 T = 0 on the take-offs' side, p_θ1 T {'>' if side > 0 else '<'} 0; the mirror "
                   "windows of the other side are in `gait.json`")
    why: list[str] = []
    failed = tos[-1]
    if not failed["planned"] and failed["p_theta1_T"] is not None:
        pT = failed["p_theta1_T"]
        inside = [w for w in windows if w["pT_min"] < pT < w["pT_max"]]
        where = (f"inside the window of (n, j) = ({inside[0]['n']}, {inside[0]['j']}), but no leg motion of the "
                 "planner's family keeps the masses clear of the ground" if inside else "outside every window")
        why = ["", f"p_θ1 T over the take-offs: {' → '.join(_fv(t['p_theta1_T'], 3) for t in tos)} kg m². The take-off "
                   f"of hop {failed.get('hop') or '—'} at t = {_fv(failed['t'], 6)} s has p_θ1 T = {_fv(pT, 4)} kg m², "
                   f"{where}: no flight plan, and the gait ends there."]
    return ["At take-off the flight is fixed by p_θ1 (the angular momentum about the centre of mass) and the time of "
            "flight T = 2 v_y / g; Eq. 6 asks for a leg rotation −2π n whose dynamic phase n ψ_g + 2π j lies in "
            "U = (a, b) p_θ1 T, i.e. for p_θ1 T in a window of each (n, j). A take-off outside every window with "
            "|n| ≤ n_max (or inside but without a leg motion clear of the ground) has no flight plan and ends the gait.",
            "", *markdown_table(["hop", "t [s]", "from", "p_θ1 [kg m²/s]", "T [s]", "p_θ1 T [kg m²]", "n"], rows),
            *why,
            "", f"Windows of p_θ1 T in which Eq. 6 has the solution (n, j) (the ones {where_shown}):", "",
            *markdown_table(["n", "j", "n ψ_g + 2π j [rad]", "p_θ1 T window [kg m²]"], wrows)]


def _eig_text(z: Sequence[float]) -> str:
    re_, im = z
    return _fv(re_, 6) if abs(im) < 1e-12 else f"{_fv(re_, 6)} {'+' if im >= 0 else '−'} {_fv(abs(im), 6)}i"


#: |lambda| below which an eigenvalue of DP is reported as near 0.
_NEAR_ZERO = 0.01


def _near_zero_text(moduli: Sequence[float], difference: float) -> str:
    """What the report says about the eigenvalues near 0 (|lambda| < `_NEAR_ZERO`), from their moduli."""
    small = sorted((m for m in moduli if m < _NEAR_ZERO), reverse=True)
    why = ("the flight returns the take-off rates with the centre of mass at its take-off height, so the "
           "landing's vertical foot velocity is fixed by the rest of the state (the image of P is 5-dimensional)")
    if not small:
        return (f"No eigenvalue is near 0 (the smallest |λ| is {_fv(min(moduli), 3)}), although one should be: "
                f"{why}.")
    listed = ", ".join(_fv(m, 3) for m in small)
    if len(small) == 1:
        text = f"One eigenvalue has |λ| below {_fv(_NEAR_ZERO)} ({listed}): the zero expected because {why}."
    else:
        other = "the other says that P nearly collapses that direction" if len(small) == 2 else \
            f"the other {len(small) - 1} say that P nearly collapses those directions"
        text = (f"{len(small)} of the {len(moduli)} eigenvalues have |λ| below {_fv(_NEAR_ZERO)} ({listed}). One "
                f"zero is expected: {why}; {other} too.")
    unresolved = [m for m in small if m < difference]
    if unresolved:
        who = ("It is" if len(small) == 1 else
               f"{'All' if len(unresolved) == len(small) else len(unresolved)} of them "
               f"{'is' if len(unresolved) == 1 else 'are'}")
        text += (f" {who} below the two steps' disagreement ({_fv(difference, 3)}): 0 to the finite "
                 "differences' resolution.")
    return text


def _return_map_section(rm: Mapping[str, Any] | None) -> list[str]:
    if not rm:
        return ["Not analysed (no `return_map` section, or `return_map.enabled: false`)."]
    if rm.get("status") != "analysed":
        return [f"Not analysed: {rm.get('message')}."]
    coords = rm["coordinates"]
    units = rm["units"]
    out = [f"Section: the {rm['section']}, in s = ({', '.join(coords)}) [{', '.join(units)}] (x left out: the "
           "dynamics do not depend on it). P maps one landing to the next by simulating one cycle of the gait.", ""]
    fp = rm["fixed_point"]
    what = "Fixed point s*" if fp["converged"] else "Where the search stopped (no fixed point found)"
    out += [f"**{what}** — Newton's method from {rm.get('start')}: {fp['message']}; residual "
            f"max |P(s) − s| = {_fv(fp['residual'], 3)} (tolerance {_fv(fp['tolerance'], 3)}), "
            f"{fp['iterations']} iterations, {fp['evaluations']} evaluations of P.", ""]
    prow = fp.get("P") or [None] * 6
    out += markdown_table(["", *coords], [["start", *[_fv(v, 7) for v in fp["start"]]],
                                          ["s", *[_fv(v, 7) for v in fp["s"]]],
                                          ["P(s)", *[_fv(v, 7) for v in prow]]])
    out.append("")
    st = rm.get("stability")
    if st is None:
        out += [f"Eigenvalues: not computed — {rm.get('stability_failure')}.", ""]
    else:
        h1, h2 = st["steps"]
        rows = [[i + 1, _eig_text(a), _eig_text(b), _fv(st["moduli"][1][i], 6)]
                for i, (a, b) in enumerate(zip(*st["eigenvalues"]))]
        out += [f"Eigenvalues of DP at the {st['at']} by {'central' if st['central'] else 'forward'} differences "
                f"with steps h · max(1, |s_i|), at two steps (they agree to {_fv(st['eigenvalue_difference'], 3)}):", "",
                *markdown_table(["#", f"λ (h = {_fv(h1)})", f"λ (h = {_fv(h2)})", "|λ|"], rows), "",
                (f"**Spectral radius {_fv(st['spectral_radius'], 6)}: {st['verdict']}** "
                 f"({'below' if st['stable'] else 'not below'} 1). " if fp["converged"] else
                 f"**Spectral radius {_fv(st['spectral_radius'], 6)} at that point.** No fixed point was found, so "
                 f"there is no gait to call stable or unstable; an eigenvalue {'above' if not st['stable'] else 'below'}"
                 f" 1 says that P {'expands' if not st['stable'] else 'contracts'} deviations there. ")
                + _near_zero_text(st["moduli"][1], st["eigenvalue_difference"]), ""]
    if rm.get("mode") == "rest":
        poles = rm.get("poles") or []
        lam = max(poles) if poles else None
        decay = math.exp(lam * rm["rest_time"]) if lam is not None else None
        found = fp["converged"] and st is not None
        verdict = (f"Here, with {_fv(rm['rest_time'])} s of rest, the measured spectral radius is "
                   f"{_fv(st['spectral_radius'], 4)}." if found else
                   f"Here, with {_fv(rm['rest_time'])} s of rest, no fixed point was found: the rest is too short "
                   "for this argument (the deviations left after it still carry the next take-off out of the "
                   "domain of the flight planner).")
        out += [f"For the `rest` gait the map is trivially contracting once the rest is long enough: after each "
                f"landing the regulator (poles {_fv(poles)} 1/s) holds the robot near the equilibrium for "
                f"{_fv(rm['rest_time'])} s before exciting it again from the same orbit phase, so every deviation "
                f"at the section is multiplied by the regulator's transition matrix over the rest, which decays "
                f"like a polynomial times exp({_fv(lam)} t) (exp({_fv(lam)} × {_fv(rm['rest_time'])}) = "
                f"{_fv(decay, 3)}), and the spectral radius goes to 0 as the rest grows: the gait is the single "
                f"hop repeated, and its stability says nothing about a hopping limit cycle. {verdict} The "
                "`continuous` gait is the interesting case.", ""]
    starts = rm.get("perturbed_starts") or []
    if starts:
        rho = st["spectral_radius"] if st else None
        rows = [[s["direction"], " → ".join(_fv(e, 3) for e in s["errors"]), " ".join(_fv(r, 3) for r in s["ratios"]),
                 _fv(s["mean_rate"], 4), s["outcome"]] for s in starts]
        out += [f"Perturbed starts (distance max |s − s*| per hop; the spectral radius predicts a ratio of "
                f"{_fv(rho, 4)} per hop along the dominant eigenvector):", "",
                *markdown_table(["start", "distance from s* per hop", "ratios", "mean ratio", "outcome"], rows), ""]
    elif fp["converged"]:
        out += ["No perturbed starts (`return_map.perturbed_starts: 0`, or no eigenvalues).", ""]
    else:
        out += ["No perturbed starts: there is no fixed point to perturb.", ""]
    return out[:-1] if out and out[-1] == "" else out


def _search_section(rows: Sequence[Mapping[str, Any]], gs: Mapping[str, Any]) -> list[str]:
    amps = sorted({r["amplitude"] for r in rows})
    phases: list[Any] = []
    for r in rows:
        if r["rejoin"] not in phases:
            phases.append(r["rejoin"])
    best = max(r["hops_completed"] for r in rows)

    def ending(r: Mapping[str, Any]) -> str:
        return f"{r['outcome']} ({r['reason']})" if r.get("reason") else r["outcome"]

    endings: dict[str, int] = {}
    for r in rows:
        endings[ending(r)] = endings.get(ending(r), 0) + 1
    out = [f"The gait of this spec ({gs.get('mode')}, {gs.get('hops')} hops) was run {len(rows)} times: orbit "
           f"amplitudes {_fv(amps)} rad × {len(phases)} rejoin phases ({_fv(phases[0])}, {_fv(phases[1]) if len(phases) > 1 else ''} "
           f"… {_fv(phases[-1])}). The most hops completed by any run: **{best}** of {gs.get('hops')}.", "",
           *markdown_table(["how the runs ended", "runs"], sorted(endings.items(), key=lambda kv: (-kv[1], kv[0]))),
           "",
           "Per amplitude (every run, with p_θ1 T at each of its take-offs, is in `gait.json`, key `search`):", ""]
    table = []
    for a in amps:
        sel = [r for r in rows if r["amplitude"] == a]
        top = max(r["hops_completed"] for r in sel)
        at = [r for r in sel if r["hops_completed"] == top]
        last = [r["p_theta1_T"][-1] for r in at if r["p_theta1_T"] and r["p_theta1_T"][-1] is not None]
        table.append([_fv(a), len(sel), top, ", ".join(_fv(r["rejoin"]) for r in at[:8]) + (" …" if len(at) > 8 else ""),
                      ", ".join(sorted({ending(r) for r in at})),
                      f"{_fv(min(last), 3)} … {_fv(max(last), 3)}" if last else "—"])
    out += markdown_table(["amplitude [rad]", "runs", "most hops", "at rejoin phases", "how those ended",
                           "p_θ1 T at their failing take-off [kg m²]"], table)
    return out
