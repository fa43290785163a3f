"""A spec's ``expect`` checked against a run's result: the one place expectations are evaluated.

The schema of an entry is `twolink.experiment.spec.Expectation` (``equals``, ``approx`` + ``tol``,
or ``min``/``max`` on one metric; its ``check`` is `check_value`). Here: the value an entry names
(`metric_value`), whether it holds (`check_value`), the summary's ``expectations`` list
(`check_expectations`), why a broken outcome fails the run (`outcome_failure`), and what a saved
summary says failed (`summary_failures`, `expectation_counts`) for the runner, the API and the
batch; `expectations_follow` is `twolink report`'s check that saved expectations are the spec's.

What ``expect`` may *name* is checked at ``twolink validate`` time by `twolink.experiment.checks`.
This module imports no other spec module: spec.py imports it, so the spec and its entries are
typed here by the attributes used (`ExpectationLike`, `SpecLike`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Protocol

from ..outputs.report import format_value

__all__ = [
    "FAILED_OUTCOMES",
    "ExpectationLike",
    "SpecLike",
    "check_expectations",
    "check_value",
    "condition",
    "expectation_counts",
    "expectations_follow",
    "metric_value",
    "outcome_failure",
    "summary_failures",
]

#: Outcomes of a run that broke rather than a physical result: the run fails (exit 1, a failed
#: row in ``batch``) unless the spec's ``expect`` names the outcome; what each one means.
FAILED_OUTCOMES: dict[str, str] = {
    "integration_failed": "the integrator could not continue",
    "budget_exceeded": "the work budget ran out before t_final",
    "chattering": "contact events came too fast to resolve",
}


class ExpectationLike(Protocol):
    """One ``expect`` entry (`twolink.experiment.spec.Expectation`)."""

    metric: str
    equals: Any
    approx: float | None
    tol: float | None
    min: float | None
    max: float | None


class _SimulationLike(Protocol):
    t_final: float


class SpecLike(Protocol):
    """What of a spec (`twolink.experiment.spec.ExperimentSpec`) the checks read."""

    @property
    def expect(self) -> Sequence[ExpectationLike]: ...

    @property
    def simulation(self) -> _SimulationLike: ...


# --------------------------------------------------------------------------- one entry


def _fmt(value: Any) -> str:
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, bool) or value is None:
        return str(value).lower() if value is not None else "null"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def _as_number(value: Any) -> float | None:
    if isinstance(value, bool) or value is None:
        return None
    try:
        number = float(value)
    except (TypeError, ValueError):
        return None
    return number


def check_value(e: ExpectationLike, value: Any) -> str | None:
    """Check a metric value against one expectation.

    Parameters
    ----------
    e : Expectation
        The entry.
    value : Any
        The measured value of ``e.metric`` (``None`` if the run did not produce it).

    Returns
    -------
    str or None
        ``None`` if the expectation holds, else a message naming the metric, the
        value and the bound.
    """
    name = e.metric
    if value is None:
        return f"{name}: no value (metric missing)"
    if e.equals is not None:
        if isinstance(e.equals, str) or isinstance(value, str):
            ok = isinstance(value, str) and isinstance(e.equals, str) and value == e.equals
        else:
            ok = bool(value == e.equals)
        if ok:
            return None
        shown, wanted = _fmt(value), _fmt(e.equals)
        if shown == wanted:  # floats equal to 6 digits: show them in full, and the remedy
            shown, wanted = repr(value), repr(e.equals)
            return f"{name} = {shown}, expected exactly {wanted} (use approx and tol for floats)"
        return f"{name} = {shown}, expected {wanted}"
    number = _as_number(value)
    if number is None:
        return f"{name} = {_fmt(value)} is not a number"
    if e.approx is not None and e.tol is not None:
        if abs(number - e.approx) <= e.tol:
            return None
        return f"{name} = {_fmt(number)}, expected {_fmt(e.approx)} ± {_fmt(e.tol)}"
    if e.min is not None and not number >= e.min:
        return f"{name} = {_fmt(number)}, expected >= {_fmt(e.min)}"
    if e.max is not None and not number <= e.max:
        return f"{name} = {_fmt(number)}, expected <= {_fmt(e.max)}"
    return None


def condition(e: ExpectationLike) -> str:
    """The entry's condition as the summary and the report show it (``= hopped``, ``0.45 ± 0.01``)."""
    if e.equals is not None:
        return f"= {format_value(e.equals)}"
    if e.approx is not None:
        return f"{format_value(e.approx)} ± {format_value(e.tol)}"
    if e.min is not None and e.max is not None:
        return f"in [{format_value(e.min)}, {format_value(e.max)}]"
    return f">= {format_value(e.min)}" if e.min is not None else f"<= {format_value(e.max)}"


def metric_value(metrics: Mapping[str, Any], outcome: str, name: str) -> Any:
    """Value of an expectation's metric: ``outcome`` or a dotted path into ``metrics``.

    Path parts index nested mappings (``plan.n``) and, when numeric, lists
    (``orbits.0.min_Fy``). Missing values are None.
    """
    if name == "outcome":
        return outcome
    node: Any = metrics
    for part in name.split("."):
        if isinstance(node, Mapping) and part in node:
            node = node[part]
        elif isinstance(node, list) and part.lstrip("-").isdigit() and -len(node) <= int(part) < len(node):
            node = node[int(part)]
        else:
            return None
    return node


# --------------------------------------------------------------------------- a run


def check_expectations(spec: SpecLike, metrics: Mapping[str, Any], outcome: str) -> list[dict[str, Any]]:
    """The summary's ``expectations``: per entry of ``spec.expect``, its metric, condition, the
    value found, whether it passed and the message when it did not."""
    results = []
    for e in spec.expect:
        value = metric_value(metrics, outcome, e.metric)
        message = check_value(e, value)
        results.append({"metric": e.metric, "condition": condition(e), "value": value,
                        "passed": message is None, "message": message})
    return results


def outcome_failure(spec: SpecLike, outcome: str, metrics: Mapping[str, Any]) -> str | None:
    """Why a run that ended with a broken outcome (`FAILED_OUTCOMES`) failed; None otherwise.

    A spec whose ``expect`` names the outcome (``{metric: outcome, equals: <outcome>}``)
    asked for it, and the run does not fail on it.
    """
    if outcome not in FAILED_OUTCOMES:
        return None
    if any(e.metric == "outcome" and e.equals == outcome for e in spec.expect):
        return None
    text = f"outcome {outcome}: {FAILED_OUTCOMES[outcome]}"
    t_end = metrics.get("t_end")
    if outcome == "budget_exceeded" and isinstance(t_end, (int, float)):
        text += (f"; the partial trajectory (to t = {format_value(t_end, 6)} s of t_final = "
                 f"{format_value(spec.simulation.t_final)} s) was written")
    return text + f" (the run fails unless the spec expects it: {{metric: outcome, equals: {outcome}}})"


def expectations_follow(saved: Any, spec: SpecLike, metrics: Mapping[str, Any], outcome: str) -> bool:
    """Whether a saved summary's ``expectations`` are what ``spec.expect`` gives for the saved
    metrics and outcome (metric, passed and message of each entry, in order)."""
    recomputed = check_expectations(spec, metrics, outcome)
    return isinstance(saved, list) and len(saved) == len(recomputed) and all(
        isinstance(s, Mapping) and s.get("metric") == r["metric"] and s.get("passed") == r["passed"]
        and s.get("message") == r["message"]
        for s, r in zip(saved, recomputed))


# --------------------------------------------------------------------------- a summary


def summary_failures(summary: Mapping[str, Any]) -> list[str]:
    """Why the run of ``summary`` failed (empty when it passed): its ``outcome_failure`` first,
    then the message of each failed expectation, when they are enforced (a run with overrides
    reports the spec's expectations but does not fail on them)."""
    enforced = summary.get("expectations_enforced", True)
    failed = [e["message"] for e in summary.get("expectations") or [] if not e["passed"] and enforced]
    return ([summary["outcome_failure"]] if summary.get("outcome_failure") else []) + failed


def expectation_counts(summary: Mapping[str, Any]) -> tuple[int, int]:
    """How many expectations the summary checked, and how many of them failed (enforced or not)."""
    expectations = summary.get("expectations") or []
    return len(expectations), sum(not e["passed"] for e in expectations)
