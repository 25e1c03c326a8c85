"""Timed trajectories stay within velocity and acceleration limits and follow the waypoints."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from headadapt_cli.timing import time_parameterize

V_MAX = np.array([1.5, 1.5, 1.5, 1.5, 4.0, 4.0, 4.0])


def finite_difference_limits(tr):
    h = np.diff(tr.t_s)[:, None]
    v = np.diff(tr.q_rad, axis=0) / h
    a = np.diff(v, axis=0) / h[1:]
    return np.abs(v).max(axis=0), np.abs(a).max(axis=0)


@given(st.integers(0, 10_000), st.floats(0.005, 0.2), st.floats(1.0, 10.0))
@settings(max_examples=40, deadline=None)
def test_random_waypoints_within_limits(seed, step, a_max):
    rng = np.random.default_rng(seed)
    K = int(rng.integers(2, 80))
    q = np.cumsum(rng.normal(0.0, step, (K, 7)), axis=0)
    t = np.arange(K) * 0.05
    tr = time_parameterize(t, q, V_MAX, a_max, rate_hz=100.0)
    v, a = finite_difference_limits(tr)
    assert np.all(v <= V_MAX * (1 + 1e-6))
    assert np.all(a <= a_max * (1 + 1e-6))
    assert np.all(np.isfinite(tr.q_rad))
    np.testing.assert_allclose(tr.q_rad[0], q[0], atol=1e-12)
    np.testing.assert_allclose(tr.q_rad[-1], q[-1], atol=1e-12)
    np.testing.assert_allclose(np.diff(tr.t_s), 0.01, atol=1e-9)


def test_feasible_smooth_path_keeps_its_schedule_and_shape():
    t = np.arange(0.0, 5.0, 0.05)
    q = 0.3 * np.sin(np.outer(t, np.linspace(0.5, 1.1, 7)))
    tr = time_parameterize(t, q, V_MAX, 4.0)
    assert tr.stretch_s < 0.1
    # passes close to every waypoint (within |Δv|·τ/8)
    q_at_knots = np.array([np.interp(tr.knot_t_s, tr.t_s, c) for c in tr.q_rad.T]).T
    assert np.abs(q_at_knots - q)[1:-1].max() < 1e-3


def test_too_fast_waypoints_are_slowed_not_clipped():
    q = np.array([np.zeros(7), np.full(7, 1.0)])
    tr = time_parameterize(np.array([0.0, 0.05]), q, V_MAX, 4.0)
    v, a = finite_difference_limits(tr)
    assert tr.t_s[-1] > 1.0 / 1.5  # 1 rad at 1.5 rad/s at least
    assert np.all(v <= V_MAX * (1 + 1e-6)) and np.all(a <= 4.0 * (1 + 1e-6))
    np.testing.assert_allclose(tr.q_rad[-1], 1.0)
