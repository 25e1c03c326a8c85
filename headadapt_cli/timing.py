"""Joint waypoints -> a timed trajectory within velocity and acceleration limits.

Linear segments with parabolic blends through the waypoints ("LSPB via points"): each segment is
crossed at constant joint velocity, and at each waypoint the velocity changes at constant
acceleration over a blend centred on it. Segment durations start from the waypoints' own times and
are stretched only where a joint would exceed its velocity limit or where blends would overlap.
The trajectory starts and ends at rest, passes within ``|Δv|·τ/8`` of each interior waypoint and
ends exactly on the last one. Units: s, rad, rad/s, rad/s².
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TimedTrajectory:
    """Samples at a fixed rate: ``t_s`` (M,), ``q_rad`` and ``qd_rad_s`` (M, n).

    ``knot`` (M,) is the index of the last waypoint at or before each sample on the stretched
    clock and ``knot_u`` (M,) the fraction of the way to the next one; ``knot_t_s`` (K,) the
    waypoints' times on that clock; ``stretch_s`` how much longer than the waypoints' own span the
    trajectory is (blends at the ends included). Samples are uniform; after the end, at rest.
    """

    t_s: np.ndarray
    q_rad: np.ndarray
    qd_rad_s: np.ndarray
    knot: np.ndarray
    knot_u: np.ndarray
    knot_t_s: np.ndarray
    stretch_s: float


def accel_limits(v_max_rad_s: np.ndarray, accel_rad_s2: float) -> np.ndarray:
    """Per-joint acceleration limits [rad/s²]: ``accel_rad_s2`` for the joints of the slowest
    velocity limit (Baxter's shoulders and elbows), scaled up with the velocity limit for faster
    joints (the wrists), so every joint reaches its top speed in the same time."""
    v = np.asarray(v_max_rad_s, dtype=float)
    return accel_rad_s2 * v / v.min()


def _blends(dt: np.ndarray, dq: np.ndarray, a_max: np.ndarray):
    v = dq / dt[:, None]
    n = dq.shape[1]
    v_ext = np.vstack([np.zeros((1, n)), v, np.zeros((1, n))])
    dv = np.diff(v_ext, axis=0)                       # (K, n) velocity change at each knot
    tau = np.max(np.abs(dv) / a_max, axis=1)          # (K,) shortest blend meeting a_max
    return v_ext, dv, tau


def time_parameterize(t_s: np.ndarray, q_rad: np.ndarray, v_max_rad_s: np.ndarray,
                      a_max_rad_s2: np.ndarray | float, rate_hz: float = 100.0,
                      max_iterations: int = 200,
                      min_segment_s: np.ndarray | None = None) -> TimedTrajectory:
    """Time waypoints ``q_rad`` (K, n) at nominal times ``t_s`` (K,) within the limits;
    ``min_segment_s`` (K − 1,): the least duration of each segment (e.g. a tool speed cap near
    the person's face), stretched like a velocity limit."""
    t_s = np.asarray(t_s, dtype=float)
    q = np.asarray(q_rad, dtype=float)
    K, n = q.shape
    v_max = np.broadcast_to(np.asarray(v_max_rad_s, dtype=float), (n,))
    a_max = np.broadcast_to(np.asarray(a_max_rad_s2, dtype=float), (n,))
    if K == 1:
        return TimedTrajectory(np.zeros(1), q.copy(), np.zeros_like(q), np.zeros(1, int),
                               np.zeros(1), np.zeros(1), 0.0)
    dq = np.diff(q, axis=0)
    dt = np.maximum(np.diff(t_s), 1e-6)
    dt = np.maximum(dt, np.max(np.abs(dq) / v_max, axis=1) * (1 + 1e-9))
    if min_segment_s is not None:
        dt = np.maximum(dt, np.asarray(min_segment_s, dtype=float))
    for _ in range(max_iterations):
        v_ext, dv, tau = _blends(dt, dq, a_max)
        need = 0.5 * (tau[:-1] + tau[1:])
        short = need > dt * (1 + 1e-12)
        if not short.any():
            break
        # stretching a segment lowers its velocity, hence both blends next to it
        dt = np.where(short, np.maximum(dt * 1.02, need * 1.0001), dt)
    v_ext, dv, tau = _blends(dt, dq, a_max)
    acc = np.where(tau[:, None] > 0, dv / np.where(tau > 0, tau, 1.0)[:, None], 0.0)
    knot_t = np.concatenate([[0.0], np.cumsum(dt)]) + 0.5 * tau[0]
    t_end = knot_t[-1] + 0.5 * tau[-1]
    t_out = np.arange(int(np.ceil(t_end * rate_hz - 1e-9)) + 1) / rate_hz
    i = np.clip(np.searchsorted(knot_t, t_out, side="right") - 1, 0, K - 1)   # knot at/before
    nxt = np.minimum(i + 1, K - 1)
    # a sample in [t_i, t_i+1) lies in knot i's blend, knot i+1's blend, or on the segment
    j = np.where((i + 1 < K) & (knot_t[nxt] - t_out <= 0.5 * tau[nxt]), nxt, i)
    rel = t_out - knot_t[j]
    in_blend = np.abs(rel) <= 0.5 * tau[j] + 1e-15
    # linear part: the segment the sample lies on passes through q[i] with velocity v_ext[i + 1]
    # (rows gathered by take: the same rows as indexing, several times faster)
    qd_lin = v_ext.take(i + 1, axis=0)
    q_lin = q.take(i, axis=0) + qd_lin * (t_out - knot_t[i])[:, None]
    tb = (rel + 0.5 * tau[j])[:, None]
    v_j, acc_j = v_ext.take(j, axis=0), acc.take(j, axis=0)
    q_bl = q.take(j, axis=0) + v_j * rel[:, None] + 0.5 * acc_j * tb ** 2
    qd_bl = v_j + acc_j * tb
    q_out = np.where(in_blend[:, None], q_bl, q_lin)
    qd_out = np.where(in_blend[:, None], qd_bl, qd_lin)
    done = t_out >= t_end
    q_out[done] = q[-1]
    qd_out[done] = 0.0
    seg = np.append(dt, 1.0)
    u = np.clip((t_out - knot_t[i]) / seg[i], 0.0, 1.0)
    u[i == K - 1] = 0.0
    return TimedTrajectory(t_s=t_out, q_rad=q_out, qd_rad_s=qd_out, knot=i, knot_u=u,
                           knot_t_s=knot_t, stretch_s=float(t_end - (t_s[-1] - t_s[0])))
