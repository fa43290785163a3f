"""Zeno accumulations of impacts: a bouncing foot's touchdowns converging to a time, and their limit.

With a coefficient of restitution e > 0 (`twolink.model.impact.impact_map`) a foot that lands
bounces, and if it keeps falling back (the ground cannot hold it up between bounces, but nothing
lifts it either) the bounces shrink: the flights between touchdowns form a sequence whose
durations tend to zero and whose touchdown times t_k converge to a finite t_inf (a Zeno
execution; the bouncing ball is the classic one: flight k lasts 2 e^k v_1 / g, a geometric
sequence with ratio e). A simulator that follows it event by event stalls at t_inf, and
ours would end ``chattering``. Hybrid-systems tools instead detect the accumulation and continue
from its limit in the post-Zeno dynamics: the foot on the ground (y = 0, dy = 0), a holonomic
constraint (Ames, Zheng, Gregg, Sastry, "Is there life after Zeno?", 2006: the "completed"
hybrid system). `twolink.sim.hybrid.simulate` does that with `accumulation` below, on both
integrators (the transitions are its own, whatever integrates the phases).

The detector. After each bounce (a touchdown whose impact leaves the foot moving up), the
touchdown times of the current run of consecutive bounces (no other event between them) are
read: when the last ``flights`` flight durations shrink with a common ratio r < 1 (every
consecutive ratio in (0, 1), within ``ratio_tol`` of each other), the sequence is taken as
geometric and its limit is extrapolated from the last flight Delta_k,

    t_inf = t_k + Delta_k r / (1 - r),

the sum of the flights still to come. The simulator follows the bounces until that remainder
is below ``SimulationOptions.zeno_horizon`` (default 1e-9 s), then jumps to t_inf: it keeps
the state of the last bounce, sets y = dy = 0 and asks the contact logic for the ground mode
(`twolink.model.contact.consistent_ground_mode`: stance when the pinning force is in the
friction cone with Fy >= 0, else a consistent slide). It records an event ``zeno`` (detail:
the impacts, the ratio, the last impact's time) and the metric ``zeno_resolved`` counts them.
When no ground mode is consistent at the limit (the foot would need Fy < 0 to stay and falls
back whenever it leaves), the run ends ``chattering`` there, as before.

What it can and cannot find. It finds accumulations of impacts whose flights shrink
geometrically, the generic case near the limit: Newton's law makes each take-off's normal
velocity e times the landing's, and over a flight of duration Delta the state, hence the foot's
normal acceleration, moves by O(Delta), so the ratio of consecutive flights tends to e (the
robot's rotation changes it by O(Delta); an impact whose coefficient `impact_map` lowered to
create no energy changes it too).
It cannot find an accumulation that is not geometric (a ratio that drifts by more than
``ratio_tol`` over ``flights`` flights); the chatter guard still ends such a run. One whose ratio
drifts more slowly (flights like 1/k^2 far out, ratios creeping toward 1) is taken as geometric,
and its t_inf is then off by the order of the remainder, i.e. of ``zeno_horizon``. It does not treat accumulations of other transitions (slip starts and stops, cone
exits), which are not impacts; those end ``chattering`` too. The limit state is the state of the
last bounce, not extrapolated: its error is the motion during the remainder, below
``zeno_horizon`` times the rates (1e-9 s by default, far below the integration tolerances),
and output samples falling inside the remainder are not written. The late bounces, whose
flights are shorter than the first integration step, end with a touchdown marked ``grazing``
(`twolink.sim.events`: the touchdown guard is zero where they start). Bounces of a geometric run
do not count toward the chatter guard; a run that stays geometric without its remainder
reaching the horizon (a ratio within rounding of 1) ends on the work budget.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

#: Default number of consecutive shrinking flights that make a sequence geometric.
ZENO_FLIGHTS = 4
#: Default spread allowed between the ratios of consecutive flight durations.
ZENO_RATIO_TOL = 0.02
#: Default remainder t_inf - t_k [s] below which the simulator jumps to the limit.
ZENO_HORIZON = 1e-9


@dataclass(frozen=True)
class Accumulation:
    """A geometric run of bounces and its extrapolated limit.

    Attributes
    ----------
    t_limit : float
        The accumulation time t_inf = t_k + Delta_k r / (1 - r) [s].
    ratio : float
        r, the ratio of the last flight duration to the one before [-].
    impacts : int
        Touchdowns in the run so far (the first one included).
    remainder : float
        t_limit - t_k, the flights still to come [s].
    """

    t_limit: float
    ratio: float
    impacts: int
    remainder: float


def accumulation(
    times: Sequence[float], flights: int = ZENO_FLIGHTS, ratio_tol: float = ZENO_RATIO_TOL,
) -> Accumulation | None:
    """The accumulation of the touchdown times ``times`` [s] of consecutive bounces, or None.

    Geometric when the last ``flights`` (>= 3) flight durations all shrink, their consecutive
    ratios lying in (0, 1) within ``ratio_tol`` of each other; the limit is extrapolated from
    the last flight with the last ratio (see the module docstring).
    """
    if flights < 3:
        raise ValueError(f"an accumulation needs at least 3 flights to be judged geometric (got {flights})")
    if len(times) < flights + 1:
        return None
    last = [float(t) for t in times[-(flights + 1):]]
    durations = [b - a for a, b in zip(last, last[1:])]
    if min(durations) <= 0.0:
        return None
    ratios = [b / a for a, b in zip(durations, durations[1:])]
    if not all(0.0 < r < 1.0 for r in ratios) or max(ratios) - min(ratios) > ratio_tol:
        return None
    r = ratios[-1]
    remainder = durations[-1] * r / (1.0 - r)
    return Accumulation(last[-1] + remainder, r, len(times), remainder)
