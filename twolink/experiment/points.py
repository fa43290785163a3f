"""One point of a map: build, simulate, metrics; a plain row, no files.

`evaluate_point` is what every worker (a local process or a Dask worker) runs. It takes the
point's resolved spec as plain data and returns the row of `MAP_COLUMNS`; it writes nothing
and draws nothing. Its metrics are those of a single ``twolink run`` of the same spec (the
functions of `twolink.experiment.metrics`, called the same way), so a point of a map and
the same spec run alone agree.

Each row has an ``outcome`` (what happened: ``hopped``, ``slid``, ``no_drift_cancellation``,
``fell``, ``build_error``, ``invalid`` ...) and a ``reason`` (why, as a category):

* the cause a controller gave (`ControllerFailure.reason`): ``eq6_no_solution``,
  ``no_clear_leg_motion``, ``com_not_rising``, ``torque_limit``, ``early_touchdown``,
  ``decoupling_near_zero``, ``torque_lifts_foot_at_start``;
* for ``build_error`` and ``invalid``: the spec key at fault (``controller.orbit.amplitude``);
* otherwise the outcome itself (``hopped``, ``slid``, ``fell``, ...).
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .._version import __version__
from ..outputs.dataset import _jsonable
from ..sim.hybrid import simulate
from .build import BuildError, build
from .checks import check_buildable
from .metrics import MAP_POINT_OUTCOMES, simulate_metrics
from .spec import ExperimentSpec

__all__ = [
    "prune_point_cache",
    "MAP_COLUMNS",
    "HASH_EXCLUDED",
    "code_version",
    "evaluate_point",
    "point_key",
    "WORKER_DIED",
    "worker_died_row",
    "row_problem",
    "row_reason",
    "ROW_FIELDS",
]

#: Metric columns of a map row: name -> (unit, description). ``n`` and the counts are integers.
MAP_COLUMNS: dict[str, tuple[str, str]] = {
    "takeoff_time": ("s", "time of the first take-off"),
    "n": ("", "leg rotations of the flight plan (Eq. 6)"),
    "advance": ("m", "foot x at the end minus at the start"),
    "time_of_flight": ("s", "take-off to the first touchdown"),
    "takeoff_tracking_error": ("rad", "max |theta - theta_ref| of theta1, theta2 at take-off"),
    "min_clearance_foot": ("m", "lowest foot height between take-off and landing (interior minima)"),
    "min_clearance_joint": ("m", "lowest joint height in flight"),
    "min_clearance_tip": ("m", "lowest tip height in flight"),
    "peak_torque": ("N m", "largest |u| over the run's samples"),
    "max_torque_flight": ("N m", "largest |u| in flight"),
    "bounces_after_landing": ("", "flights after the planned landing"),
    "flight_time_after_landing": ("s", "time in the air after the planned landing"),
    "slides_before_takeoff": ("", "slides that start before the take-off"),
    "delta_theta1": ("rad", "theta1 at landing minus at take-off"),
    "delta_theta2": ("rad", "theta2 at landing minus at take-off"),
    "landing_error_theta1": ("rad", "|landing - take-off theta1| mod 2 pi"),
    "landing_error_theta2": ("rad", "|landing - take-off theta2| mod 2 pi"),
    "final_distance_from_equilibrium": ("rad", "max wrapped angle error from the equilibrium at the end"),
    "slide_count": ("", "slides of a regulator run"),
    "distance_per_cycle": ("m", "foot travel per orbit period of a sliding run"),
    "x_final": ("m", "foot x at the end"),
    "t_end": ("s", "simulated time at the end"),
    "cone_exit_amplitude": ("rad", "orbit_forces: smallest amplitude that leaves the static cone"),
    "negative_fy_amplitude": ("rad", "orbit_forces: smallest amplitude that needs Fy < 0"),
    "largest_valid_amplitude": ("rad", "orbit_forces: largest amplitude with a valid orbit"),
}
_INT_COLUMNS = frozenset({"n", "bounces_after_landing", "slides_before_takeoff", "slide_count"})
#: The fields of a point's row, in order (a map's row adds its index and grid values in front).
ROW_FIELDS = ("outcome", "reason", "message", *MAP_COLUMNS)

#: Spec roots that do not change a point's result, left out of its cache key.
HASH_EXCLUDED = ("name", "description", "outputs", "expect")


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """twolink's version and a SHA-256 of its source files: ``0.1.0+<16 hex digits>``.

    Any change to a ``.py`` file of the package gives a new code version, so cached results
    of the old code are not used.
    """
    root = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(path.relative_to(root).as_posix().encode())
        digest.update(b"\0")
        digest.update(path.read_bytes())
        digest.update(b"\0")
    return f"{__version__}+{digest.hexdigest()[:16]}"


def point_key(spec_dict: Mapping[str, Any], version: str | None = None) -> str:
    """Cache key of a point: SHA-256 of its resolved spec (without `HASH_EXCLUDED`) and the code version."""
    data = {k: v for k, v in spec_dict.items() if k not in HASH_EXCLUDED}
    canonical = json.dumps({"spec": data, "code": version or code_version()}, sort_keys=True,
                           separators=(",", ":"), ensure_ascii=False, allow_nan=False)
    return hashlib.sha256(canonical.encode("utf-8")).hexdigest()


def row_reason(outcome: str, reason: str | None) -> str:
    """The reason category of an outcome: the controller's cause if it gave one, else the outcome."""
    return reason or outcome


def row_problem(row: Mapping[str, Any], outcomes: frozenset[str] = MAP_POINT_OUTCOMES) -> str | None:
    """What makes ``row`` not a row `evaluate_point` could have made, or None when it could be one.

    Checks the fields of `ROW_FIELDS` (others are not looked at): ``outcome`` one of
    ``outcomes``, ``reason`` and ``message`` strings, each metric null, an integer (the counts)
    or a finite float.
    """
    for name in ROW_FIELDS:
        if name not in row:
            return f"{name}: missing"
    outcome = row["outcome"]
    if not isinstance(outcome, str) or outcome not in outcomes:
        return f"outcome: {outcome!r} is not an outcome of a map point"
    for name in ("reason", "message"):
        if not isinstance(row[name], str):
            return f"{name}: {row[name]!r} is not a string"
    for name in MAP_COLUMNS:
        value = row[name]
        if value is None:
            continue
        if name in _INT_COLUMNS:
            if not isinstance(value, int) or isinstance(value, bool):
                return f"{name}: {value!r} is not an integer"
        elif not isinstance(value, float) or not math.isfinite(value):
            return f"{name}: {value!r} is not a finite number"
    return None


def _typed(name: str, value: Any) -> Any:
    if value is None:
        return None
    if name in _INT_COLUMNS:
        return int(value)
    return float(value)


def _row(outcome: str, reason: str, message: str, metrics: Mapping[str, Any]) -> dict[str, Any]:
    row: dict[str, Any] = {"outcome": outcome, "reason": reason, "message": message}
    for name in MAP_COLUMNS:
        row[name] = _typed(name, metrics.get(name))
    return json.loads(json.dumps(_jsonable(row), allow_nan=False))


#: Reason of a point whose worker process died while running it (killed, out of memory): a
#: transient fault, never cached, so a re-run computes the point again.
WORKER_DIED = "worker_process_died"


def worker_died_row(message: str) -> dict[str, Any]:
    """The row of a point whose worker process died (outcome ``integration_failed``, reason `WORKER_DIED`)."""
    return _row("integration_failed", WORKER_DIED, message, {})


def evaluate_point(spec_dict: Mapping[str, Any]) -> dict[str, Any]:
    """Build, simulate and measure one point; return its row (outcome, reason, message, metrics).

    ``spec_dict`` is a resolved spec of kind ``simulate`` or ``orbit_forces`` (as
    `ExperimentSpec.resolved_dict` gives it). A spec that cannot be built gives outcome
    ``build_error`` with the key at fault as the reason; a physical failure is the run's
    outcome. Values are JSON types (NaN and infinities as None).
    """
    spec = ExperimentSpec.model_validate(dict(spec_dict))
    try:
        if spec.kind == "orbit_forces":
            from .kinds.orbit_forces import _scan  # the amplitude scan exactly as a single run makes it

            check_buildable(spec, expectations=False)
            scan, _ = _scan(spec)
            return _row("completed", "completed", "orbit force analysis (no simulation)", scan)
        if spec.kind != "simulate":
            raise ValueError(f"a map point must be of kind simulate or orbit_forces, not {spec.kind!r}")
        setup = build(spec)
    except BuildError as err:
        return _row("build_error", err.key, err.message, {})
    traj = simulate(setup.params, setup.controller, setup.initial_state, setup.options)
    metrics, outcome = simulate_metrics(spec, setup, traj)
    u = np.abs(np.asarray(traj.u, dtype=float))
    metrics["peak_torque"] = float(np.nanmax(u)) if np.isfinite(u).any() else None
    return _row(outcome, row_reason(outcome, metrics.get("reason")), traj.message, metrics)


def evaluate_remote(spec_dict: Mapping[str, Any]) -> tuple[dict[str, Any], str]:
    """`evaluate_point` plus the worker's `code_version` (a map refuses results of other code)."""
    return evaluate_point(spec_dict), code_version()


#: Directory names of the point cache's code versions (`code_version`) and the files in them.
_POINT_VERSION = re.compile(r"[0-9A-Za-z.\-]+\+[0-9a-f]{16}")
_POINT_FILES = (".json",)


def prune_point_cache(root: str | os.PathLike[str], version: str) -> list[Path]:
    """Prune the map point cache ``root`` when ``version``'s directory does not exist yet.

    Other code versions' entries are never reused; their directories go by the policy of
    `twolink.experiment.caches.prune_versions` (not written to for 30 days, or beyond the 4 most
    recently written and not written to for a day). Returns the directories removed; never fails.
    """
    from .caches import prune_versions

    current = Path(root) / version
    try:
        if current.exists():
            return []
    except OSError:
        return []
    return prune_versions(root, version, pattern=_POINT_VERSION, suffixes=_POINT_FILES)
