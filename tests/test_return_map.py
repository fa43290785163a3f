"""The Poincaré return map of the hopping gait: fixed point, Jacobian eigenvalues, convergence (issue 12).

The method is checked first on contrived maps with known fixed points and eigenvalues, then on
the simulated rest gait at the paper's parameters.
"""

import math

import numpy as np
import pytest

from twolink.control.return_map import (
    SECTION_COORDINATES,
    CycleFailure,
    LandingReturnMap,
    fd_jacobian,
    find_fixed_point,
    iterate_from,
    section_coordinates,
    section_state,
    sorted_eigenvalues,
    stability,
)


def contrived_map(eigenvalues, s_star, curvature=0.3, seed=1):
    """P(s) = s* + A e + curvature (e_0^2, e_1 e_2, ...) with e = s - s*: a nonlinear map whose
    fixed point is s* and whose Jacobian there is A = V diag(eigenvalues) V^-1 (real V for real
    spectra, a real block form for complex pairs)."""
    rng = np.random.default_rng(seed)
    n = len(s_star)
    blocks = np.zeros((n, n))
    i = 0
    lam = list(eigenvalues)
    while i < n:
        z = lam[i]
        if abs(complex(z).imag) > 0:
            a, b = z.real, z.imag
            blocks[i:i + 2, i:i + 2] = [[a, b], [-b, a]]
            i += 2
        else:
            blocks[i, i] = float(np.real(z))
            i += 1
    V = rng.normal(size=(n, n)) + 2 * np.eye(n)
    A = V @ blocks @ np.linalg.inv(V)

    def P(s):
        e = np.asarray(s, dtype=float) - s_star
        quad = curvature * np.r_[e[0] ** 2, e[:-1] * e[1:]]
        return s_star + A @ e + quad

    return P, A


S_STAR = np.array([0.5, 1.8, 0.01, -3.6, -4.0, 7.8])  # a landing-like point


def test_contrived_map_fixed_point_and_known_eigenvalues():
    lam = [0.6, 0.3 + 0.4j, 0.3 - 0.4j, -0.2, 0.05, 0.0]
    P, A = contrived_map(lam, S_STAR)
    for method in ("newton", "hybr"):
        fp = find_fixed_point(P, S_STAR + 0.05, tol=1e-10, h=1e-6, central=True, method=method)
        assert fp.converged and fp.residual <= 1e-10 and fp.method == method
        assert np.max(np.abs(P(fp.s) - fp.s)) <= fp.tolerance
        assert np.allclose(fp.s, S_STAR, atol=1e-9)
    st = stability(P, fp.s)
    expected = sorted_eigenvalues(A)
    for found in st.eigenvalues:
        assert np.allclose(found, expected, atol=1e-6)
    assert np.allclose(np.sort(np.abs(expected))[::-1], [0.6, 0.5, 0.5, 0.2, 0.05, 0.0], atol=1e-12)
    assert st.spectral_radius == pytest.approx(0.6, abs=1e-6) and st.stable and st.verdict == "stable"
    assert st.eigenvalue_difference < 1e-6


def test_contrived_map_convergence_rate_is_the_spectral_radius():
    lam = [0.7, 0.2, -0.1, 0.05, 0.01, 0.0]
    P, A = contrived_map(lam, S_STAR, curvature=0.0)
    w, V = np.linalg.eig(A)
    v = np.real(V[:, np.argmax(np.abs(w))])
    conv = iterate_from(P, S_STAR, S_STAR + 1e-3 * v / np.max(np.abs(v)), hops=6)
    assert conv.outcome == "converged"
    assert np.allclose(conv.ratios, 0.7, rtol=1e-9)
    # a generic start: the other modes die out faster, the rate tends to the spectral radius
    conv = iterate_from(P, S_STAR, S_STAR + 1e-3, hops=25)
    assert conv.ratios[-1] == pytest.approx(0.7, rel=1e-3)


def test_contrived_unstable_map_is_called_unstable_and_diverges():
    lam = [1.4, 0.5, 0.2, 0.1, -0.3, 0.0]
    P, _ = contrived_map(lam, S_STAR, curvature=0.0)
    fp = find_fixed_point(P, S_STAR + 0.01, tol=1e-10, h=1e-6)  # an unstable fixed point is found too
    assert fp.converged and np.allclose(fp.s, S_STAR, atol=1e-9)
    st = stability(P, fp.s)
    assert not st.stable and st.verdict == "unstable"
    assert st.spectral_radius == pytest.approx(1.4, abs=1e-6)
    conv = iterate_from(P, S_STAR, S_STAR + 1e-6, hops=8)
    assert conv.outcome == "diverged" and conv.ratios[-1] == pytest.approx(1.4, rel=1e-2)


def test_newton_stays_inside_the_domain_of_the_map():
    """A map undefined beyond a boundary (a cycle that would not land): the line search keeps out."""
    P0, _ = contrived_map([0.5, 0.4, 0.3, 0.2, 0.1, 0.0], S_STAR, curvature=10.0)
    refused = []

    def P(s):
        if s[0] > S_STAR[0] + 0.002:
            refused.append(s)
            raise CycleFailure("no_drift_cancellation", "outside", s)
        return P0(s)

    fp = find_fixed_point(P, S_STAR - 0.5 * np.r_[1, 0.3, 0.3, 0.3, 0.3, 0.3], tol=1e-10, h=1e-6)
    assert fp.converged and np.allclose(fp.s, S_STAR, atol=1e-9)
    assert refused  # some full Newton step did leave the domain
    far = find_fixed_point(P, S_STAR + np.r_[0.05, 0, 0, 0, 0, 0], tol=1e-10, h=1e-6)
    assert not far.converged and far.residual == math.inf and "undefined at the start" in far.message


def test_forward_and_central_differences_agree_on_a_smooth_map():
    P, A = contrived_map([0.5, 0.4, 0.3, 0.2, 0.1, 0.0], S_STAR)
    assert np.allclose(fd_jacobian(P, S_STAR, 1e-5, central=True), A, atol=1e-8)
    assert np.allclose(fd_jacobian(P, S_STAR, 1e-7, central=False), A, atol=1e-5)


def test_section_coordinates_wrap_the_angles_near_a_reference():
    s = np.array([0.5 + 4 * math.pi, 1.8 - 2 * math.pi, 0.01, -3.6, -4.0, 7.8])
    state = section_state(s, x=2.0)
    assert state[0] == 2.0 and state[1] == 0.0 and np.array_equal(state[2:], s)
    assert np.allclose(section_coordinates(state, near=S_STAR), S_STAR)
    assert len(SECTION_COORDINATES) == 6
    with pytest.raises(ValueError, match="section coordinates"):  # an 8-state's x, y are no angles
        section_coordinates(state, near=state)


# ------------------------------------------------------------------ the simulated rest gait

@pytest.fixture(scope="module")
def rest_map():
    """The return map of the rest gait (1 s rests) at the paper's parameters, its first landings
    and its fixed point (about 20 simulated cycles in all)."""
    from test_gait import EQ, P, gait_controller

    from twolink.control.hop import HOPS_COMPLETED
    from twolink.sim.hybrid import SimulationOptions, simulate

    gait = gait_controller(hops=8, gait="rest", rest_time=1.0)
    first = gait_controller(hops=1, stop_after_hops=True)
    tr = simulate(P, first, EQ.state(), SimulationOptions(t_final=2.0, max_step=0.01))
    assert tr.outcome == HOPS_COMPLETED
    Pm = LandingReturnMap(P, gait, SimulationOptions(t_final=3.5, max_step=0.01))
    landings = [section_coordinates(tr.state[-1])]  # the landing of the hop from standing
    for _ in range(3):  # the gait: each landing maps to the next
        landings.append(Pm(landings[-1]))
    fp = find_fixed_point(Pm, landings[-1], tol=1e-7, jac0=np.zeros((6, 6)))
    P_star = Pm(fp.s)
    st = stability(Pm, fp.s, steps=(1e-4, 3e-5), central=False)
    return Pm, np.array(landings), fp, P_star, st


def test_a_cycle_longer_than_the_time_bound_says_it_did_not_land_in_time(rest_map):
    from test_gait import P, gait_controller

    from twolink.sim.hybrid import SimulationOptions

    Pm, landings, *_ = rest_map
    short = LandingReturnMap(P, gait_controller(hops=8, gait="rest", rest_time=1.0),
                             SimulationOptions(t_final=0.05, max_step=0.01))
    with pytest.raises(CycleFailure) as err:
        short(landings[-1])
    assert err.value.outcome == "cycle_time_exceeded"
    assert "did not land within 0.05 s" in str(err.value) and "return_map.cycle_time" in str(err.value)
    fp = find_fixed_point(short, landings[-1])
    assert not fp.converged and "P is undefined at the start: cycle_time_exceeded" in fp.message
    assert "reached t_final" not in fp.message


def test_rest_gait_fixed_point_satisfies_P_of_s_equals_s(rest_map):
    Pm, landings, fp, P_star, _ = rest_map
    assert fp.converged, fp.message
    assert np.max(np.abs(P_star - fp.s)) <= fp.tolerance == 1e-7
    # it is the landing the gait settles to: the forward iterates approach it
    err = np.max(np.abs(landings - fp.s), axis=1)
    assert err[-1] < 1e-3 * err[0] and np.all(np.diff(err) < 0)


def test_rest_gait_eigenvalues_agree_at_two_steps_and_say_stable(rest_map):
    _, _, fp, _, st = rest_map
    l1, l2 = st.eigenvalues
    assert st.eigenvalue_difference < 2e-3, (l1, l2)
    assert st.stable and st.verdict == "stable"
    # 1 s of rest under the paper's poles (-5 1/s) damps a landing deviation ~10-fold
    assert 0.03 < st.spectral_radius < 0.3
    # the flight returns the take-off rates, so the landing's dy follows from the rest: DP has rank 5
    assert np.min(np.abs(l2)) < 1e-3


def test_rest_gait_converges_at_the_rate_of_the_spectral_radius(rest_map):
    Pm, _, fp, P_star, st = rest_map
    w, V = np.linalg.eig(st.jacobians[1])
    k = int(np.argmax(np.abs(w)))
    assert abs(w[k].imag) < 1e-9  # the dominant eigenvalue is real here
    v = np.real(V[:, k])
    start = fp.s + 1e-3 * v / np.max(np.abs(v))
    conv = iterate_from(Pm, fp.s, start, hops=2)
    assert conv.outcome == "converged"
    assert np.allclose(conv.ratios, st.spectral_radius, rtol=0.1), (conv.ratios, st.spectral_radius)
