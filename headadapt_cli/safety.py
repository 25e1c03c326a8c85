"""The person check: every output sample of a run against the person's body (keep-out margin,
contact zone, speed near the face), the first violation, the figures.

At each sample the robot's parts (:class:`~headadapt_cli.collision.ArmGeometry`: the moving
arm's collision geometry and the held object) are placed by the output joints and the body
(:mod:`headadapt_cli.person`) by the head pose the run used there. Distances:

1. Broad phase: every (robot part, body part) pair's distance between bounding capsules (the
   head's bounding sphere), a lower bound of the true distance, for all samples at once.
2. Narrow phase: the pairs whose bound is within the keep-out margin plus 2 cm get their exact
   distance from coal (signed: a negative distance is a penetration depth). Pairs farther away
   keep the bound: every distance under that reach is exact, every one beyond it a lower bound
   (the conservative side); "near the face" is decided on these figures, so a bound within the
   near-face radius counts as near.

A sample violates the keep-out when a pair's distance is below the margin, except the held
object against the head where the task has a contact zone (:data:`CONTACT_ZONES`: the lips
for ``bottle``) and both hold: the head's nearest point lies within the zone's radius of its
centre (the task's head task point) and the tool's task point is inside the cone around the
demonstrated approach direction. Near the face (any robot part within ``near_face_radius_m``
of the head), the tool's speed (its frame's origin and its task point, whichever is faster)
and its closing speed toward the head's task point must stay at or under the cap.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np

from headadapt_cli.chain import fk_frames
from headadapt_cli.collision import HELD_OBJECTS, ArmGeometry
from headadapt_cli.geometry import (
    norm_last,
    pose_inv,
    pose_mul,
    quat_to_matrix,
    transform_point,
)
from headadapt_cli.person import PARTS, Person, body_layout, body_pose, cone_cos, place_body

log = logging.getLogger(__name__)

#: task -> the name of its contact zone (centred on the task's head task point); other tasks
#: have none: nothing may come within the keep-out margin of the person
CONTACT_ZONES: dict[str, str] = {"bottle": "lips"}
#: the output samples' broad phase runs on every STRIDE-th sample, and on those between where
#: the motion since leaves the bound within reach of a decision
STRIDE = 5
#: pairs whose bound is within this much beyond the keep-out margin are measured exactly [m]
NARROW_REACH_M = 0.02
#: the timing aims at this share of the near-face speed cap (the blends between segments, and
#: the arc a straight joint-space segment makes, pass a little above the segments' speed)
SPEED_CAP_SHARE = 0.8
#: the timing caps a segment whose end is within the near-face radius plus this [m] (the tool
#: may come nearer between two control steps than at either)
NEAR_SLACK_M = 0.05
#: the approach cone's apex lies this far behind the zone centre, against the approach [m]: a
#: task point held within ~1.5 cm of the centre (30° cone) is inside it whatever its direction
CONE_APEX_BACK_M = 0.03
#: the demonstrated task point gives the cone's direction where it lies at least this far
#: from the zone centre [m]; nearer, the selected demonstrations' mean direction
DIRECTION_MIN_M = 0.015
#: a speed within this of the cap [m/s] is at the cap (finite differences of the samples)
SPEED_TOL_MPS = 1e-3


@dataclass(frozen=True)
class ContactZone:
    """Where the held object may touch: ``name``, centre ``centre_head_m`` and the demonstrated
    approach directions (unit, ``head`` frame): ``approach_demo_head`` (N, 3) each
    demonstration's, ``approach_head`` (3,) their mean (used where no selection is known)."""

    name: str
    centre_head_m: np.ndarray
    approach_head: np.ndarray
    approach_demo_head: np.ndarray

    def approach_at(self, selected: np.ndarray | None, weights: np.ndarray | None,
                    p_demo_head_m: np.ndarray | None = None) -> np.ndarray:
        """The approach direction (M, 3) at M samples whose demonstrations ``selected`` (M, k)
        weigh ``weights`` (M, k) (the plan's, eq. 2): from the zone centre to the demonstrated
        task point ``p_demo_head_m`` (M, 3) at that phase where it lies at least
        :data:`DIRECTION_MIN_M` from the centre (the demonstrations' own way in and out), else
        the weighted mean of the selected demonstrations' directions; the mean of all
        demonstrations' without a selection (``None``)."""
        if selected is None or weights is None:
            return self.approach_head[None, :]
        ids = np.clip(np.asarray(selected, dtype=np.int64), 0, len(self.approach_demo_head) - 1)
        w = np.where(np.isfinite(weights), weights, 0.0)
        u = np.einsum("mk,mki->mi", w, self.approach_demo_head[ids])
        n = np.linalg.norm(u, axis=1, keepdims=True)
        u = np.where(n > 1e-9, u / np.maximum(n, 1e-12), self.approach_head[None, :])
        if p_demo_head_m is None:
            return u
        v = p_demo_head_m - self.centre_head_m
        dist = np.linalg.norm(v, axis=1, keepdims=True)
        return np.where(dist >= DIRECTION_MIN_M, v / np.maximum(dist, 1e-12), u)


@dataclass(frozen=True)
class Violation:
    """The first violation: time [s], robot part, body part, distance [m] (or speed [m/s])."""

    kind: str          # "keep-out" or "speed"
    t_s: float
    link: str
    part: str
    value: float
    limit: float

    def describe(self) -> str:
        if self.kind == "keep-out":
            return (f"{self.link} {self.value * 100:.1f} cm from the {self.part} at "
                    f"t={self.t_s:.2f} s (keep-out margin {self.limit * 100:g} cm)")
        return (f"{self.link} at {self.value:.3f} m/s within the near-face radius at "
                f"t={self.t_s:.2f} s (cap {self.limit:g} m/s)")


@dataclass(frozen=True)
class PersonReport:
    """The check of one run at M output samples: ``distance_m`` (M, P) the least distance of
    any robot part to each body part (contact-zone pairs included), ``checked_m`` (M, P) the
    same without the contact-zone pairs that were allowed, ``nearest_link`` (M, P) the robot
    part behind ``checked_m``, ``in_contact`` (M,) the samples using the contact zone,
    ``near_face`` (M,), ``tool_speed_mps`` and ``closing_speed_mps`` (M,), ``keep_out`` and
    ``too_fast`` (M,) the violating samples, ``first`` the first violation or None."""

    t_s: np.ndarray
    distance_m: np.ndarray
    checked_m: np.ndarray
    nearest_link: np.ndarray
    in_contact: np.ndarray
    near_face: np.ndarray
    tool_speed_mps: np.ndarray
    closing_speed_mps: np.ndarray
    keep_out: np.ndarray
    too_fast: np.ndarray
    first: Violation | None
    source: str = ""
    body: dict[str, Any] | None = None

    def columns(self) -> dict[str, np.ndarray]:
        """trajectory.parquet's person columns: ``person_<part>_m`` (the checked distance per
        body part), ``person_contact``, ``near_face``, ``tool_speed_mps``,
        ``closing_speed_mps``."""
        cols: dict[str, np.ndarray] = {f"person_{part}_m": self.checked_m[:, j]
                                       for j, part in enumerate(PARTS)}
        cols.update(person_contact=self.in_contact, near_face=self.near_face,
                    tool_speed_mps=self.tool_speed_mps, closing_speed_mps=self.closing_speed_mps)
        return cols

    def sample_flags(self) -> np.ndarray:
        """The flag bits of the violating output samples (``FLAG_KEEP_OUT``, ``FLAG_TOO_FAST``)."""
        from headadapt_cli.plan import FLAG_KEEP_OUT, FLAG_TOO_FAST

        return (np.where(self.keep_out, FLAG_KEEP_OUT, 0)
                | np.where(self.too_fast, FLAG_TOO_FAST, 0)).astype(np.int64)

    def metrics(self, limits, zone: ContactZone | None) -> dict[str, Any]:
        """The flat figures (metric name -> value) and the per-part minima for summary.json."""
        dt = np.diff(self.t_s, prepend=self.t_s[0])
        near = self.near_face
        out: dict[str, Any] = {
            "min_person_distance_m": _r(self.checked_m.min()),
            "keep_out_violations": int(np.count_nonzero(self.keep_out)),
            "person_keep_out_s": _r(float(np.sum(dt[self.keep_out]))),
            "near_face_max_speed_mps": _r(float(np.max(self.tool_speed_mps[near]))
                                          if near.any() else 0.0),
            "near_face_speed_violations": int(np.count_nonzero(self.too_fast)),
        }
        parts = {}
        for j, part in enumerate(PARTS):
            i = int(np.argmin(self.checked_m[:, j]))
            parts[part] = {"min_distance_m": _r(self.checked_m[i, j]),
                           "link": str(self.nearest_link[i, j]), "t_s": _r(self.t_s[i])}
        section = {
            "checked": True, "source": self.source, "body": self.body,
            "limits": {k: getattr(limits, k) for k in (
                "keep_out_margin_m", "near_face_radius_m", "near_face_speed_mps",
                "contact_zone_radius_m", "contact_cone_deg")},
            "parts": parts, "contact_zone": None if zone is None else zone.name,
            "contact_s": _r(float(np.sum(dt[self.in_contact]))),
            "near_face_s": _r(float(np.sum(dt[near]))),
            "near_face_max_closing_mps": _r(float(np.max(self.closing_speed_mps[near]))
                                            if near.any() else 0.0),
            "first_violation": None if self.first is None else self.first.describe(),
        }
        return {"metrics": out, "person": section}


def _r(x: float) -> float:
    return round(float(x), 6)


@numba.njit(cache=True)
def _point_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """The distance of point ``p`` from segment ``ab`` (3,)."""
    ab0, ab1, ab2 = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    ap0, ap1, ap2 = p[0] - a[0], p[1] - a[1], p[2] - a[2]
    t = (ap0 * ab0 + ap1 * ab1 + ap2 * ab2) / max(ab0 * ab0 + ab1 * ab1 + ab2 * ab2, 1e-12)
    t = min(max(t, 0.0), 1.0)
    return math.sqrt((ap0 - t * ab0) ** 2 + (ap1 - t * ab1) ** 2 + (ap2 - t * ab2) ** 2)


@numba.njit(cache=True)
def _segment_segment(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray) -> float:
    """The distance between segments ``a0a1`` and ``b0b1`` (3,) (the closest points' clamped
    parameters, as in Ericson's *Real-Time Collision Detection* § 5.1.9)."""
    tiny = 1e-12
    d1 = a1 - a0
    d2 = b1 - b0
    r = a0 - b0
    a = d1[0] * d1[0] + d1[1] * d1[1] + d1[2] * d1[2]
    e = d2[0] * d2[0] + d2[1] * d2[1] + d2[2] * d2[2]
    f = d2[0] * r[0] + d2[1] * r[1] + d2[2] * r[2]
    c = d1[0] * r[0] + d1[1] * r[1] + d1[2] * r[2]
    b = d1[0] * d2[0] + d1[1] * d2[1] + d1[2] * d2[2]
    denom = a * e - b * b
    s = min(max((b * f - c * e) / denom, 0.0), 1.0) if denom > tiny else 0.0
    t = (b * s + f) / e if e > tiny else 0.0
    if t < 0.0:
        s = min(max(-c / a, 0.0), 1.0) if a > tiny else 0.0
    elif t > 1.0:
        s = min(max((b - c) / a, 0.0), 1.0) if a > tiny else 0.0
    t = min(max(t, 0.0), 1.0)
    out = 0.0
    for i in range(3):
        out += (a0[i] + s * d1[i] - b0[i] - t * d2[i]) ** 2
    return math.sqrt(out)


@numba.njit(cache=True)
def _segments_kernel(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray,
                     out: np.ndarray) -> None:
    for i in range(out.shape[0]):
        out[i] = _segment_segment(a0[i], a1[i], b0[i], b1[i])


def segment_distance(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray,
                     b1: np.ndarray) -> np.ndarray:
    """The distance between segments ``a0a1`` and ``b0b1`` (``(..., 3)`` broadcast)."""
    arrays = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (a0, a1, b0, b1)))
    shape = arrays[0].shape[:-1]
    flat = [np.ascontiguousarray(x.reshape(-1, 3)) for x in arrays]
    out = np.empty(len(flat[0]))
    _segments_kernel(flat[0], flat[1], flat[2], flat[3], out)
    return out.reshape(shape)


@numba.njit(cache=True)
def _broad_kernel(frames: np.ndarray, part_joint: np.ndarray, part_ends: np.ndarray,
                  part_r: np.ndarray, part_group: np.ndarray, group_joint: np.ndarray,
                  group_c: np.ndarray, group_r: np.ndarray, A: np.ndarray, B: np.ndarray,
                  body_r: np.ndarray, reach: float, d: np.ndarray, near: np.ndarray) -> None:
    """The broad phase at M samples: ``d`` (M, G, P) ← a lower bound of each (robot part, body
    part) pair's distance; ``near`` (M,) ← whether a joint's sphere came within ``reach``.

    First the distance of each joint's bounding sphere (centre ``group_c`` (K, 3) in the frame
    of joint ``group_joint``, radius ``group_r``) from each body capsule (``A``, ``B`` (M, P, 3),
    ``body_r`` (P,)); where that is under ``reach``, the part's own capsule (``part_ends``
    (G, 2, 3) in the frame of joint ``part_joint``, radius ``part_r``) instead. ``frames``
    (M, J, 3, 4): every joint's ``[R | p]`` in ``base``."""
    n_group = group_joint.shape[0]
    n_body = A.shape[1]
    dg = np.empty((n_group, n_body))
    c = np.empty(3)
    e0 = np.empty(3)
    e1 = np.empty(3)
    for m in range(frames.shape[0]):
        any_near = False
        for k in range(n_group):
            f = frames[m, group_joint[k]]
            for i in range(3):
                c[i] = (f[i, 0] * group_c[k, 0] + f[i, 1] * group_c[k, 1]
                        + f[i, 2] * group_c[k, 2] + f[i, 3])
            for j in range(n_body):
                dg[k, j] = _point_segment(c, A[m, j], B[m, j]) - group_r[k] - body_r[j]
                if dg[k, j] < reach:
                    any_near = True
        near[m] = any_near
        for g in range(part_joint.shape[0]):
            k = part_group[g]
            placed = False
            for j in range(n_body):
                if dg[k, j] >= reach:
                    d[m, g, j] = dg[k, j]
                    continue
                if not placed:
                    f = frames[m, part_joint[g]]
                    for i in range(3):
                        e0[i] = (f[i, 0] * part_ends[g, 0, 0] + f[i, 1] * part_ends[g, 0, 1]
                                 + f[i, 2] * part_ends[g, 0, 2] + f[i, 3])
                        e1[i] = (f[i, 0] * part_ends[g, 1, 0] + f[i, 1] * part_ends[g, 1, 1]
                                 + f[i, 2] * part_ends[g, 1, 2] + f[i, 3])
                    placed = True
                d[m, g, j] = (_segment_segment(e0, e1, A[m, j], B[m, j]) - part_r[g]
                              - body_r[j])


@numba.njit(cache=True)
def _head_capsule(R: np.ndarray, p: np.ndarray, axis: int, half_m: float, a: np.ndarray,
                  b: np.ndarray) -> None:
    """``a``, ``b`` (3,) ← the head capsule's end points: ``half_m`` either side of the head
    centre ``p`` along its longest axis (column ``axis`` of ``R``)."""
    for i in range(3):
        a[i] = p[i] - R[i, axis] * half_m
        b[i] = p[i] + R[i, axis] * half_m


@numba.njit(cache=True)
def _clearance_kernel(q: np.ndarray, T: np.ndarray, v_index: np.ndarray, n_v: int,
                      placement: np.ndarray, axis: np.ndarray, prismatic: np.ndarray,
                      column: np.ndarray, root: np.ndarray, layout: np.ndarray, head_axis: int,
                      head_half_m: float, part_joint: np.ndarray, part_ends: np.ndarray,
                      part_r: np.ndarray, part_group: np.ndarray, group_joint: np.ndarray,
                      group_c: np.ndarray, group_r: np.ndarray, body_r: np.ndarray,
                      reach: float) -> float:
    """The least broad-phase bound over all pairs at one configuration: arm joints ``q`` (n,)
    (model velocity indices ``v_index``), head ``T`` (7,); as :meth:`PersonCheck.bounds` of
    that one sample, compiled end to end (the control loop asks this at every step)."""
    q_v = np.zeros((1, n_v))
    for i in range(q.shape[0]):
        q_v[0, v_index[i]] = q[i]
    frames = np.empty((1, placement.shape[0] + 1, 3, 4))
    frames[0, 0] = root
    frames[:, 1:] = fk_frames(placement, axis, prismatic, column, root, q_v)
    R = np.empty((3, 3))
    A = np.empty((1, 4, 3))
    B = np.empty((1, 4, 3))
    place_body(T, layout, R, A[0, 1:], B[0, 1:])
    _head_capsule(R, T[:3], head_axis, head_half_m, A[0, 0], B[0, 0])
    d = np.empty((1, part_joint.shape[0], 4))
    near = np.empty(1, dtype=np.bool_)
    _broad_kernel(frames, part_joint, part_ends, part_r, part_group, group_joint, group_c,
                  group_r, A, B, body_r, reach, d, near)
    return d.min()


@numba.njit(cache=True)
def _between_knots(d_knots: np.ndarray, lo: np.ndarray, hi: np.ndarray, moved_lo: np.ndarray,
                   moved_hi: np.ndarray, is_knot: np.ndarray, part_min: np.ndarray,
                   part_at: np.ndarray, row_min: np.ndarray) -> None:
    """Per sample: at a knot its bounds, between knots the better of the neighbouring knots'
    bounds (``lo``, ``hi`` (M,) into ``d_knots`` (K, G, P)) less the motion since
    (``moved_lo``, ``moved_hi``); of these ``part_min`` (M, P) ← the least per body part,
    ``part_at`` (M, P) ← the robot part behind it, ``row_min`` (M,) ← the least of all."""
    for m in range(part_min.shape[0]):
        least = np.inf
        for j in range(d_knots.shape[2]):
            best = np.inf
            at = 0
            for g in range(d_knots.shape[1]):
                if is_knot[m]:
                    x = d_knots[lo[m], g, j]
                else:
                    x = max(d_knots[lo[m], g, j] - moved_lo[m], d_knots[hi[m], g, j] - moved_hi[m])
                if x < best:
                    best = x
                    at = g
            part_min[m, j] = best
            part_at[m, j] = at
            least = min(least, best)
        row_min[m] = least


@numba.njit(cache=True)
def _per_part(d: np.ndarray, allowed: np.ndarray, distance: np.ndarray, checked: np.ndarray,
              nearest: np.ndarray) -> None:
    """Per sample and body part (M, P): ``distance`` ← the least distance over the robot's
    parts, ``checked`` ← the same without the head pairs ``allowed`` (M, G) (the contact zone),
    ``nearest`` ← the robot part behind ``checked`` (the first of equals)."""
    for m in range(d.shape[0]):
        for j in range(d.shape[2]):
            least = np.inf
            kept = np.inf
            at = 0
            for g in range(d.shape[1]):
                x = d[m, g, j]
                least = min(least, x)
                if j == 0 and allowed[m, g]:
                    x = np.inf
                if x < kept:
                    kept = x
                    at = g
            distance[m, j] = least
            checked[m, j] = kept
            nearest[m, j] = at


@numba.njit(cache=True)
def _motion_one(q: np.ndarray, T: np.ndarray, q0: np.ndarray, T0: np.ndarray,
                lever: np.ndarray, body_lever: float) -> float:
    """:meth:`PersonCheck.motion_m` of one configuration (compiled: asked at every step)."""
    moved = 0.0
    for i in range(q.shape[0]):
        moved += abs(q[i] - q0[i]) * lever[i]
    dot = abs(T[3] * T0[3] + T[4] * T0[4] + T[5] * T0[5] + T[6] * T0[6])
    travel = math.sqrt((T[0] - T0[0]) ** 2 + (T[1] - T0[1]) ** 2 + (T[2] - T0[2]) ** 2)
    return moved + travel + body_lever * 2.0 * math.acos(min(1.0, dot))


@numba.njit(cache=True)
def _motion_kernel(Q: np.ndarray, T: np.ndarray, Q0: np.ndarray, T0: np.ndarray,
                   lever: np.ndarray, body_lever: float, out: np.ndarray) -> None:
    """``out`` (M,) ← :meth:`PersonCheck.motion_m` of rows ``Q``, ``T`` from ``Q0``, ``T0``."""
    for m in range(Q.shape[0]):
        out[m] = _motion_one(Q[m], T[m], Q0[m], T0[m], lever, body_lever)


@numba.njit(cache=True)
def _clear_run_kernel(Q: np.ndarray, T: np.ndarray, known: bool, q0: np.ndarray, T0: np.ndarray,
                      at: np.ndarray, lever: np.ndarray, body_lever: float, v_index: np.ndarray,
                      n_v: int, placement: np.ndarray, axis: np.ndarray, prismatic: np.ndarray,
                      column: np.ndarray, root: np.ndarray, layout: np.ndarray, head_axis: int,
                      head_half_m: float, part_joint: np.ndarray, part_ends: np.ndarray,
                      part_r: np.ndarray, part_group: np.ndarray, group_joint: np.ndarray,
                      group_c: np.ndarray, group_r: np.ndarray, body_r: np.ndarray,
                      margin: float) -> tuple[int, bool]:
    """:meth:`PersonCheck._bound_clear` over the steps ``Q`` (M, n), ``T`` (M, 7): the number
    of leading steps clear by the bound, and whether the remembered clearance changed. Where
    ``known``, ``q0``, ``T0`` and ``at[0]`` hold the last clear bound's configuration and value;
    each step clear by its own bound replaces them (in place)."""
    changed = False
    for m in range(Q.shape[0]):
        if known and at[0] - _motion_one(Q[m], T[m], q0, T0, lever, body_lever) >= margin:
            continue
        clearance = _clearance_kernel(Q[m], T[m], v_index, n_v, placement, axis, prismatic,
                                      column, root, layout, head_axis, head_half_m, part_joint,
                                      part_ends, part_r, part_group, group_joint, group_c,
                                      group_r, body_r, margin)
        if clearance < margin:
            return m, changed
        known = changed = True
        q0[:] = Q[m]
        T0[:] = T[m]
        at[0] = clearance
    return Q.shape[0], changed


@dataclass(frozen=True)
class _Broad:
    """The broad phase at M samples. At the samples ``rows`` (R,) within reach of a decision
    (all M for :meth:`PersonCheck.bounds`): the lower bounds ``d`` (R, G, P), the joint
    ``frames`` (R, J, 3, 4) and the ``body``; at every sample the least bound per body part
    ``part_min_m`` (M, P) and the robot part behind it ``part_at`` (M, P)."""

    rows: np.ndarray
    d: np.ndarray
    frames: np.ndarray
    body: Any
    part_min_m: np.ndarray
    part_at: np.ndarray


def _timed(method: Callable) -> Callable:
    """Add the method's wall and CPU time to its check's ``elapsed_s`` and ``cpu_s`` (outermost
    calls only)."""
    @functools.wraps(method)
    def wrapper(self: PersonCheck, *args: Any, **kwargs: Any) -> Any:
        if self._busy:
            return method(self, *args, **kwargs)
        self._busy = True
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            return method(self, *args, **kwargs)
        finally:
            self.elapsed_s += time.perf_counter() - t0
            self.cpu_s += time.process_time() - c0
            self._busy = False
    return wrapper


class PersonCheck:
    """The person check of one run: the robot's parts (``kin``, an ArmKinematics, with the
    task's held object), the ``person``, the task's contact zone (from ``index``, the
    demonstrations, for the approach direction) and ``params`` (TaskParams). ``elapsed_s`` and
    ``cpu_s``: the wall and CPU time spent in the check so far (its share of a run's time)."""

    def __init__(self, kin: Any, params: Any, index: Any, person: Person) -> None:
        self.elapsed_s = 0.0
        self.cpu_s = 0.0
        self._busy = False
        t0, c0 = time.perf_counter(), time.process_time()
        self.person = person
        self.limits = person.limits
        self.params = params
        self.robot = ArmGeometry(kin, HELD_OBJECTS.get(params.name, ()), params.task_point_ee_m)
        self.zone = _contact_zone(params, index, person)
        self.reach_m = self.limits.keep_out_margin_m + NARROW_REACH_M
        self._held = np.array([p.held for p in self.robot.parts])
        self._shapes = _body_shapes(person)
        b = person.body
        # how far any body point lies from the head centre: a head turn of θ moves none farther
        # than this times θ
        self._body_lever_m = max(
            float(np.max(b.head_semi_axes_m)),
            float(np.linalg.norm(b.neck_top_m)) + b.neck_radius_m,
            float(np.linalg.norm(b.neck_base_m)) + b.neck_radius_m,
            float(np.hypot(np.hypot(b.shoulder_x_m, b.shoulder_half_width_m), b.shoulder_z_m))
            + b.shoulder_radius_m,
            float(np.hypot(b.torso_x_m, b.torso_bottom_z_m)) + b.torso_radius_m)
        self._clear_at: tuple[np.ndarray, np.ndarray, float] | None = None
        # the head ellipsoid inside a capsule along its longest axis; the body's radii
        axes = np.asarray(b.head_semi_axes_m)
        self._head_axis = int(np.argmax(axes))
        head_r = float(np.max(np.delete(axes, self._head_axis)))
        self._head_half_m = float(axes[self._head_axis]) - head_r
        self._body_r_m = np.array([head_r, b.neck_radius_m, b.shoulder_radius_m,
                                   b.torso_radius_m])
        self._layout = body_layout(b)
        self.elapsed_s = time.perf_counter() - t0
        self.cpu_s = time.process_time() - c0
        log.info("person check: %s (%s), keep-out margin %g m, near the face (%g m) at most "
                 "%g m/s, contact zone %s", person.source, ", ".join(PARTS),
                 self.limits.keep_out_margin_m, self.limits.near_face_radius_m,
                 self.limits.near_face_speed_mps,
                 "none" if self.zone is None else
                 f"{self.zone.name} (radius {self.limits.contact_zone_radius_m:g} m, cone "
                 f"{self.limits.contact_cone_deg:g}°)")

    # -- distances --

    def bounds(self, Q_rad: np.ndarray, T_base_head: np.ndarray,
               reach_m: float | None = None, head_only: bool = False) -> _Broad:
        """Broad phase at M samples: lower bounds (M, G, P) and what the narrow phase needs;
        the parts' capsules refine the bound of the pairs whose coarse bound (one sphere per
        joint for the parts moving with it) is under ``reach_m`` (default: the larger of the
        near-face radius and the exact reach). ``head_only``: the head's pairs alone (P = 1,
        the same figures as its column of the whole). Compiled (:func:`_broad_kernel`)."""
        robot = self.robot
        frames = robot.joint_frames(Q_rad)
        body = body_pose(self.person.body, T_base_head)
        half = body.head_R[:, :, self._head_axis] * self._head_half_m
        A = np.concatenate([(body.head_p_m - half)[:, None], body.capsule_a_m], axis=1)
        B = np.concatenate([(body.head_p_m + half)[:, None], body.capsule_b_m], axis=1)
        reach = (max(self.limits.near_face_radius_m, self.reach_m) if reach_m is None
                 else reach_m)
        body_r = self._body_r_m
        if head_only:
            A, B, body_r = (np.ascontiguousarray(A[:, :1]), np.ascontiguousarray(B[:, :1]),
                            body_r[:1])
        M = len(frames)
        d = np.empty((M, len(robot.parts), A.shape[1]))
        near = np.empty(M, dtype=np.bool_)
        _broad_kernel(frames, robot.part_joint, robot.part_ends_m, robot.radius_m,
                      robot.part_group, robot.group_joint, robot.group_centre_m,
                      robot.group_radius_m, A, B, body_r, float(reach), d, near)
        part_min = np.empty((M, A.shape[1]))
        part_at = np.empty(part_min.shape, dtype=np.int64)
        _per_part(d, np.zeros(d.shape[:2], dtype=np.bool_), part_min, part_min.copy(), part_at)
        return _Broad(np.arange(M), d, frames, body, part_min, part_at)

    def motion_m(self, Q_rad: np.ndarray, T_base_head: np.ndarray, q0_rad: np.ndarray,
                 T0_base_head: np.ndarray) -> np.ndarray:
        """How far (at most) any robot part or body point moved between ``q0_rad``,
        ``T0_base_head`` and each of ``Q_rad`` (M, 7), ``T_base_head`` (M, 7) [m]: joint
        changes times their levers, plus the head's travel and its turn times the body's
        extent. Two configurations' pair distances differ by no more than this."""
        Q, T = np.atleast_2d(Q_rad), np.atleast_2d(T_base_head)
        # writable C-ordered rows (a broadcast view is read-only: a second compiled variant of
        # _motion_one beside the control loop's)
        Q0 = np.array(np.broadcast_to(q0_rad, Q.shape), dtype=float)
        T0 = np.array(np.broadcast_to(T0_base_head, T.shape), dtype=float)
        out = np.empty(len(Q))
        _motion_kernel(Q, T, Q0, T0, self.robot.lever_m, self._body_lever_m, out)
        return out

    def strided_bounds(self, Q_rad: np.ndarray, T_base_head: np.ndarray,
                       reach_m: float | None = None, head_only: bool = False) -> _Broad:
        """:meth:`bounds` at every :data:`STRIDE`-th sample; the samples between keep the
        better of their neighbours' bounds less the motion since (:meth:`motion_m`), and are
        computed themselves only where that falls within reach of a decision (``head_only``:
        of the head's pairs alone)."""
        M = len(Q_rad)
        reach = max(self.limits.near_face_radius_m, self.reach_m) if reach_m is None else reach_m
        if M <= 2 * STRIDE:
            return self.bounds(Q_rad, T_base_head, reach, head_only)
        knots = np.arange(0, M, STRIDE)
        if knots[-1] != M - 1:
            knots = np.append(knots, M - 1)
        at = self.bounds(Q_rad[knots], T_base_head[knots], reach, head_only)
        lo = np.searchsorted(knots, np.arange(M), side="right") - 1
        hi = np.minimum(lo + 1, len(knots) - 1)
        is_knot = np.zeros(M, dtype=np.bool_)
        is_knot[knots] = True
        part_min = np.empty((M, at.d.shape[2]))
        part_at = np.empty(part_min.shape, dtype=np.int64)
        row_min = np.empty(M)
        _between_knots(at.d, lo, hi,
                       self.motion_m(Q_rad, T_base_head, Q_rad[knots[lo]], T_base_head[knots[lo]]),
                       self.motion_m(Q_rad, T_base_head, Q_rad[knots[hi]], T_base_head[knots[hi]]),
                       is_knot, part_min, part_at, row_min)
        # the samples within reach of a decision: their own bounds (a knot's are at hand)
        rows = np.flatnonzero(row_min < reach)
        if not rows.size:
            return _Broad(rows, np.empty((0,) + at.d.shape[1:]),
                          np.empty((0,) + at.frames.shape[1:]), None, part_min, part_at)
        redo = rows[~is_knot[rows]]
        d = np.empty((len(rows),) + at.d.shape[1:])
        knot_rows = is_knot[rows]
        d[knot_rows] = at.d[lo[rows[knot_rows]]]
        if redo.size:
            again = self.bounds(Q_rad[redo], T_base_head[redo], reach, head_only)
            d[~knot_rows] = again.d
            part_min[redo] = again.part_min_m
            part_at[redo] = again.part_at
        return _Broad(rows, d, self.robot.joint_frames(Q_rad[rows]),
                      body_pose(self.person.body, T_base_head[rows]), part_min, part_at)

    def distances(self, Q_rad: np.ndarray, T_base_head: np.ndarray, exact_within_m: float):
        """The broad phase (:meth:`strided_bounds`) with its distances at its ``rows`` (R, G, P)
        made exact (coal) where the bound is under ``exact_within_m`` (the bound elsewhere); the
        head's nearest point (R, G, 3) in ``base`` where measured (NaN elsewhere)."""
        import coal

        broad = self.strided_bounds(Q_rad, T_base_head)
        d, body = broad.d, broad.body
        witness = np.full(d.shape[:2] + (3,), np.nan)
        sub = np.flatnonzero(broad.part_min_m[broad.rows].min(axis=1) < exact_within_m)
        near = np.argwhere(d[sub] < exact_within_m)
        near[:, 0] = sub[near[:, 0]]
        if not len(near):
            return broad, witness
        request, result = coal.DistanceRequest(), coal.DistanceResult()
        request.enable_signed_distance = True
        parts = self.robot.parts
        for m, g, j in near:
            result.clear()
            M_part = self.robot.part_placement(broad.frames, int(m), int(g))
            tf_robot = coal.Transform3s(M_part[:3, :3], M_part[:3, 3])
            R_body, p_body = _body_placement(body, int(m), int(j))
            dist = coal.distance(parts[g].shape, tf_robot, self._shapes[j],
                                 coal.Transform3s(R_body, p_body), request, result)
            d[m, g, j] = dist
            if j == 0:
                witness[m, g] = np.array(result.getNearestPoint2())
        return broad, witness

    # -- the control loop's question --

    @_timed
    def step_clear_for(self, waypoint: Any) -> Callable[[np.ndarray, np.ndarray], bool]:
        """:meth:`step_clear` with the contact cone of the demonstrations a control step's
        ``waypoint`` selected (its ``ids`` and ``weights``)."""
        return functools.partial(self.step_clear, selected=np.asarray(waypoint.ids)[None],
                                 weights=np.asarray(waypoint.weights)[None],
                                 T_head_ee_demo=np.asarray(waypoint.T_head_ee_demo)[None])

    @_timed
    def step_clear(self, q_rad: np.ndarray, T_base_head: np.ndarray,
                   selected: np.ndarray | None = None, weights: np.ndarray | None = None,
                   T_head_ee_demo: np.ndarray | None = None) -> bool:
        """Whether joints ``q_rad`` (n,) keep the keep-out margin from the person whose head is
        at ``T_base_head`` (7,) (the contact zone allowed, as on the output samples, with the
        cone of the demonstrations ``selected`` (1, k) weighing ``weights`` (1, k), at their
        pose ``T_head_ee_demo`` (1, 7)): :meth:`steps_clear` of that one step."""
        return self.steps_clear(q_rad[None], T_base_head[None], selected, weights,
                                T_head_ee_demo) == 1

    @_timed
    def steps_clear(self, Q_rad: np.ndarray, T_base_head: np.ndarray,
                    selected: np.ndarray | None = None, weights: np.ndarray | None = None,
                    T_head_ee_demo: np.ndarray | None = None) -> int:
        """How many of M successive control steps, joints ``Q_rad`` (M, n) with the head at
        ``T_base_head`` (M, 7), keep the keep-out margin from the person, counted up to the
        first that does not: each asked in turn as :meth:`step_clear` asks one (``selected``,
        ``weights`` (M, k) and ``T_head_ee_demo`` (M, 7) the rows of its contact cone), the
        clearance remembered from one to the next, so the answers are the same whether the
        steps are asked one at a time or together. The broad-phase bound decides a step
        clear, compiled over the steps (:func:`_clear_run_kernel`); a step it leaves under the
        margin gets the exact distances with the contact zone allowed."""
        margin = self.limits.keep_out_margin_m
        Q = np.ascontiguousarray(Q_rad, dtype=float)
        T = np.ascontiguousarray(T_base_head, dtype=float)

        def rows(x: np.ndarray | None, i: int) -> np.ndarray | None:
            return None if x is None else x[i:i + 1]

        done = 0
        while done < len(Q):
            done += self._bound_clear(Q[done:], T[done:])
            if done == len(Q):
                break
            # under the margin by the bound: the exact distances decide
            report = self.check(np.zeros(1), Q[done:done + 1], T[done:done + 1],
                                exact_within_m=margin, speeds=False,
                                selected=rows(selected, done), weights=rows(weights, done),
                                T_head_ee_demo=rows(T_head_ee_demo, done))
            if report.keep_out[0]:
                break
            done += 1
        return done

    def _bound_clear(self, Q: np.ndarray, T: np.ndarray) -> int:
        """How many leading steps of ``Q`` (M, n), ``T`` (M, 7) the broad-phase bound finds at
        least the keep-out margin from the person: a step is, when neither the arm nor the body
        moved enough since the last bound that was (remembered in ``_clear_at``) to close it
        down to the margin, or its own bound is (then remembered)."""
        margin = self.limits.keep_out_margin_m
        robot = self.robot
        if robot.chain is None:
            for m in range(len(Q)):
                if self._clear_at is not None:
                    q0, T0, clear0 = self._clear_at
                    if clear0 - _motion_one(Q[m], T[m], q0, T0, robot.lever_m,
                                            self._body_lever_m) >= margin:
                        continue
                clearance = float(self.bounds(Q[m:m + 1], T[m:m + 1], margin).d.min())
                if clearance < margin:
                    return m
                self._clear_at = (np.array(Q[m]), np.array(T[m]), clearance)
            return len(Q)
        known = self._clear_at is not None
        q0 = np.array(self._clear_at[0] if self._clear_at is not None else np.zeros(Q.shape[1]))
        T0 = np.array(self._clear_at[1] if self._clear_at is not None else np.zeros(7))
        at = np.array([self._clear_at[2] if self._clear_at is not None else -np.inf])
        c = robot.chain
        count, changed = _clear_run_kernel(
            Q, T, known, q0, T0, at, robot.lever_m, self._body_lever_m, robot.v_index,
            robot.model.nv, c.placement, c.axis, c.prismatic, c.column, robot.M_base_world[:3],
            self._layout, self._head_axis, self._head_half_m, robot.part_joint,
            robot.part_ends_m, robot.radius_m, robot.part_group, robot.group_joint,
            robot.group_centre_m, robot.group_radius_m, self._body_r_m, margin)
        if changed:
            self._clear_at = (q0, T0, float(at[0]))
        return int(count)

    # -- the output samples --

    @_timed
    def check(self, t_s: np.ndarray, Q_rad: np.ndarray, T_base_head: np.ndarray,
              exact_within_m: float | None = None, speeds: bool = True,
              T_base_tool: np.ndarray | None = None, selected: np.ndarray | None = None,
              weights: np.ndarray | None = None,
              T_head_ee_demo: np.ndarray | None = None) -> PersonReport:
        """The check at M output samples: times ``t_s`` (M,), joints ``Q_rad`` (M, n), head used
        ``T_base_head`` (M, 7); ``T_base_tool`` (M, 7) the tool's poses at ``Q_rad`` where
        already known (the kinematics' FK), ``selected`` and ``weights`` (M, k) the
        demonstrations the plan selected at each sample's control step and ``T_head_ee_demo``
        (M, 7) their pose at the sample's phase: the contact cone follows the demonstrated
        direction there (:meth:`ContactZone.approach_at`; without them, the mean of all)."""
        lim = self.limits
        reach = self.reach_m if exact_within_m is None else exact_within_m
        broad, witness = self.distances(Q_rad, T_base_head, reach)
        # (bounds refined up to the near-face radius: "near the face" is decided on them)
        d, rows = broad.d, broad.rows
        M = len(t_s)
        tp = self.params.task_point_ee
        if T_base_tool is None:
            M_tool = self.robot.tool_placement(Q_rad)
            p_tool = M_tool[:, :3, 3]
            p_task = np.einsum("mij,j->mi", M_tool[:, :3, :3], tp) + p_tool
        else:
            p_tool = T_base_tool[:, :3]
            p_task = transform_point(T_base_tool, tp)
        allowed = np.zeros(d.shape[:2], dtype=bool)
        if self.zone is not None and rows.size:
            T_head_base = pose_inv(T_base_head[rows])
            approach = self.zone.approach_at(
                None if selected is None else selected[rows],
                None if weights is None else weights[rows],
                None if T_head_ee_demo is None else
                transform_point(T_head_ee_demo[rows], self.params.task_point_ee))
            apex = self.zone.centre_head_m - CONE_APEX_BACK_M * approach
            v = transform_point(T_head_base, p_task[rows]) - apex
            dist = np.linalg.norm(v, axis=1)
            in_cone = np.einsum("mi,mi->m", v, approach) >= cone_cos(lim) * dist
            w_head = transform_point(T_head_base[:, None], witness)
            at_zone = (np.linalg.norm(w_head - self.zone.centre_head_m, axis=2)
                       <= lim.contact_zone_radius_m)
            allowed = self._held[None, :] & at_zone & in_cone[:, None]
        names = np.array(self.robot.names)
        # beyond reach the broad phase's minima; within it those of the measured distances
        distance_m = broad.part_min_m.copy()
        checked_m = broad.part_min_m.copy()
        nearest_g = broad.part_at.copy()
        at_rows = [np.empty((len(rows), len(PARTS))) for _ in range(2)]
        near_g = np.empty(at_rows[0].shape, dtype=np.int64)
        _per_part(d, allowed, at_rows[0], at_rows[1], near_g)
        distance_m[rows], checked_m[rows], nearest_g[rows] = at_rows[0], at_rows[1], near_g
        nearest = names[nearest_g]
        in_contact = np.zeros(M, dtype=bool)
        in_contact[rows] = allowed.any(axis=1)
        keep_out = _column_min(checked_m) < lim.keep_out_margin_m
        near_face = distance_m[:, 0] <= lim.near_face_radius_m
        tool_speed = np.zeros(M)
        closing = np.zeros(M)
        if speeds and M > 1:
            face = transform_point(T_base_head, self.params.task_point_head)
            gap = norm_last(p_task - face)
            # one finite difference for all seven columns (each column its own)
            rate = np.gradient(np.column_stack([p_task, p_tool, gap]), t_s, axis=0)
            tool_speed = np.maximum(norm_last(rate[:, :3]), norm_last(rate[:, 3:6]))
            closing = np.maximum(0.0, -rate[:, 6])
        cap = lim.near_face_speed_mps + SPEED_TOL_MPS
        too_fast = near_face & ((tool_speed > cap) | (closing > cap))
        first = _first(t_s, broad, allowed, keep_out, too_fast, tool_speed, closing, names, lim)
        return PersonReport(t_s, distance_m, checked_m, nearest, in_contact,
                            near_face, tool_speed, closing, keep_out, too_fast, first,
                            self.person.source, dataclasses.asdict(self.person.body))

    # -- the timing's cap --

    @_timed
    def segment_min_s(self, q_knots_rad: np.ndarray, T_base_head: np.ndarray) -> np.ndarray:
        """The least duration [s] of each segment between the control-step configurations
        ``q_knots_rad`` (K, 7) so that, near the face (either end's bound within the near-face
        radius plus :data:`NEAR_SLACK_M`: conservative), the tool moves at most
        :data:`SPEED_CAP_SHARE` of the cap
        (its origin, its task point, and the task point relative to the head's)."""
        lim = self.limits
        broad = self.strided_bounds(q_knots_rad, T_base_head,
                                    lim.near_face_radius_m + NEAR_SLACK_M, head_only=True)
        near = broad.part_min_m[:, 0] <= lim.near_face_radius_m + NEAR_SLACK_M
        seg_near = np.flatnonzero(near[:-1] | near[1:])
        out = np.zeros(max(len(q_knots_rad) - 1, 0))
        log.debug("timing: %d of %d segment(s) near the face, capped", len(seg_near), len(out))
        if not seg_near.size:
            return out
        # the tool only at the ends of the segments near the face
        ends = np.stack([seg_near, seg_near + 1], axis=1)
        M_tool = self.robot.tool_placement(q_knots_rad[ends.ravel()]).reshape(-1, 2, 4, 4)
        p_tool = M_tool[:, :, :3, 3]
        p_task = (np.einsum("smij,j->smi", M_tool[:, :, :3, :3], self.params.task_point_ee)
                  + p_tool)
        rel = p_task - transform_point(T_base_head[ends], self.params.task_point_head)
        step = np.max([np.linalg.norm(x[:, 1] - x[:, 0], axis=1)
                       for x in (p_tool, p_task, rel)], axis=0)
        out[seg_near] = step / (SPEED_CAP_SHARE * lim.near_face_speed_mps)
        return out


def _column_min(a: np.ndarray) -> np.ndarray:
    """The least of each row of ``a`` (M, P), column by column (``a.min(axis=1)`` without its
    reduction over a short axis)."""
    return functools.reduce(np.minimum, a.T[1:], a[:, 0])


def _first(t_s, broad, allowed, keep_out, too_fast, tool_speed, closing, names,
           lim) -> Violation | None:
    bad = np.flatnonzero(keep_out | too_fast)
    if not bad.size:
        return None
    i = int(bad[0])
    if keep_out[i]:
        # a sample under the margin is within reach: among the broad phase's rows
        r = int(np.searchsorted(broad.rows, i))
        checked = broad.d[r].copy()
        checked[:, 0] = np.where(allowed[r], np.inf, checked[:, 0])
        g, j = np.unravel_index(int(np.argmin(checked)), checked.shape)
        return Violation("keep-out", float(t_s[i]), str(names[g]), PARTS[j],
                         float(checked[g, j]), lim.keep_out_margin_m)
    fast = max(float(tool_speed[i]), float(closing[i]))
    return Violation("speed", float(t_s[i]), "tool" if tool_speed[i] >= closing[i] else
                     "tool (closing)", "head", fast, lim.near_face_speed_mps)


def _body_shapes(person: Person) -> list[Any]:
    import coal

    b = person.body
    a = [float(x) for x in b.head_semi_axes_m]
    neck_len = float(np.linalg.norm(np.subtract(b.neck_top_m, b.neck_base_m)))
    return [coal.Ellipsoid(*a), coal.Capsule(b.neck_radius_m, max(neck_len, 1e-6)),
            coal.Capsule(b.shoulder_radius_m, 2.0 * b.shoulder_half_width_m),
            coal.Capsule(b.torso_radius_m, b.torso_top_z_m - b.torso_bottom_z_m)]


def _body_placement(body, m: int, j: int) -> tuple[np.ndarray, np.ndarray]:
    """Rotation and position of body part ``j`` at sample ``m`` (capsules along their z)."""
    if j == 0:
        return body.head_R[m], body.head_p_m[m]
    a, b = body.capsule_a_m[m, j - 1], body.capsule_b_m[m, j - 1]
    z = b - a
    z = z / max(np.linalg.norm(z), 1e-12)
    x = np.cross([0.0, 1.0, 0.0] if abs(z[1]) < 0.9 else [1.0, 0.0, 0.0], z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z]), 0.5 * (a + b)


def _contact_zone(params: Any, index: Any, person: Person) -> ContactZone | None:
    """The task's contact zone with the approach directions of its demonstrations: per
    demonstration the mean direction, in the ``head`` frame, from the zone centre to the tool's
    task point over its samples within the near-face radius of it (a demonstration that never
    came that near takes the mean of the others'); and the mean of all of them."""
    name = CONTACT_ZONES.get(params.name)
    if name is None:
        return None
    centre = params.task_point_head
    T_head_ee = pose_mul(pose_inv(index.T_base_head), index.T_base_ee)    # (N, P, 7)
    v = transform_point(T_head_ee, params.task_point_ee) - centre
    dist = np.linalg.norm(v, axis=-1)
    use = (dist > 1e-3) & (dist <= max(person.limits.near_face_radius_m, 0.05))
    if not use.any():
        use = dist > 1e-3
    unit = np.where(use[..., None], v / np.maximum(dist, 1e-12)[..., None], 0.0)
    u = unit.sum(axis=(0, 1))
    n = float(np.linalg.norm(u))
    approach = u / n if n > 1e-9 else quat_to_matrix(np.array([0, 0, 0, 1.0]))[:, 0]
    per_demo = unit.sum(axis=1)
    norms = np.linalg.norm(per_demo, axis=1, keepdims=True)
    per_demo = np.where(norms > 1e-9, per_demo / np.maximum(norms, 1e-12), approach)
    spread = np.degrees(np.arccos(np.clip(per_demo @ approach, -1.0, 1.0)))
    log.info("contact zone %s at %s m (head frame), demonstrated approach direction %s (mean "
             "of %d demonstration(s), each within %.1f° of it; the cone follows the ones "
             "selected)", name, np.round(centre, 3).tolist(), np.round(approach, 3).tolist(),
             len(per_demo), float(spread.max()))
    return ContactZone(name, centre, approach, per_demo)
