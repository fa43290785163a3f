"""What ``twolink validate`` checks beyond the schema: the spec can be built and its ``expect`` names exist.

Both checks ask the spec's kind (`twolink.experiment.registry`): `Kind.check` builds what the
run would build, `Kind.metric_names` and `Kind.outcomes` say what ``expect`` may name.
"""

from __future__ import annotations

import difflib

from .build import BuildError
from .metrics import known_subkeys
from .registry import get_kind
from .spec import ExperimentSpec

__all__ = ["check_buildable", "check_expectation_names"]


def check_buildable(spec: ExperimentSpec, expectations: bool = True) -> None:
    """Raise `BuildError` when a valid spec cannot be built (what ``twolink run`` would refuse).

    simulate: everything `build` makes; orbit_forces: the equilibrium and every analysed
    orbit; sweep: nothing per point (a point that cannot be built is a ``build_error`` row of
    the sweep, not a reason to refuse it). With ``expectations`` each ``expect`` entry must
    name a metric this kind of run reports (and ``outcome`` a possible outcome).
    """
    if expectations:
        check_expectation_names(spec)
    get_kind(spec.kind).check(spec)


def check_expectation_names(spec: ExperimentSpec) -> None:
    """Each ``expect`` entry names a metric this kind of run reports (and a possible outcome)."""
    kind = get_kind(spec.kind)
    names = kind.metric_names(spec.controller.type)
    for i, e in enumerate(spec.expect):
        root = e.metric.split(".", 1)[0]
        if e.metric == "outcome":
            outcomes = kind.outcomes
            if e.equals is not None and e.equals not in outcomes:
                close = difflib.get_close_matches(str(e.equals), sorted(outcomes), n=1)
                hint = f"; did you mean {close[0]!r}?" if close else f" (one of {', '.join(sorted(outcomes))})"
                raise BuildError(f"expect[{i}].equals", f"{e.equals!r} is not an outcome of a {spec.kind} run{hint}")
        elif root not in names:
            close = difflib.get_close_matches(root, sorted(names), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            what = kind.run_label(spec.controller.type)
            raise BuildError(f"expect[{i}].metric", f"{e.metric!r} is not a metric of a {what}{hint}")
        elif "." in e.metric and (subkeys := known_subkeys(root, spec.kind)) is not None:
            sub = e.metric.split(".")[1]
            if sub not in subkeys:
                close = difflib.get_close_matches(sub, sorted(subkeys), n=1)
                hint = f"; did you mean '{root}.{close[0]}'?" if close else f" (one of {', '.join(sorted(subkeys))})"
                raise BuildError(f"expect[{i}].metric", f"{e.metric!r}: {root} has no {sub!r}{hint}")
