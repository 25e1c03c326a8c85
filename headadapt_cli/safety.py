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
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from headadapt_cli.collision import HELD_OBJECTS, ArmGeometry
from headadapt_cli.geometry import (
    pose_inv,
    pose_mul,
    quat_to_matrix,
    transform_point,
)
from headadapt_cli.person import PARTS, Person, body_pose, cone_cos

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
#: a speed within this of the cap [m/s] is at the cap (finite differences of the samples)
SPEED_TOL_MPS = 1e-3


@dataclass(frozen=True)
class ContactZone:
    """Where the held object may touch: ``name``, centre ``centre_head_m`` and the demonstrated
    approach direction ``approach_head`` (unit), both in the ``head`` frame."""

    name: str
    centre_head_m: np.ndarray
    approach_head: np.ndarray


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


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The distance of points ``p`` from segments ``ab`` (``(..., 3)`` broadcast)."""
    ab = b - a
    ap = p - a
    den = np.maximum((ab * ab).sum(axis=-1), 1e-12)
    t = np.clip((ap * ab).sum(axis=-1) / den, 0.0, 1.0)
    return np.linalg.norm(ap - t[..., None] * ab, axis=-1)


def segment_distance(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray,
                     b1: np.ndarray) -> np.ndarray:
    """The distance between segments ``a0a1`` and ``b0b1`` (``(..., 3)`` broadcast)."""
    d1, d2, r = a1 - a0, b1 - b0, a0 - b0
    a = np.einsum("...i,...i->...", d1, d1)
    e = np.einsum("...i,...i->...", d2, d2)
    f = np.einsum("...i,...i->...", d2, r)
    c = np.einsum("...i,...i->...", d1, r)
    b = np.einsum("...i,...i->...", d1, d2)
    denom = a * e - b * b
    tiny = 1e-12
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(denom > tiny, np.clip((b * f - c * e) / np.where(denom > tiny, denom, 1),
                                           0, 1), 0.0)
        t = np.where(e > tiny, (b * s + f) / np.where(e > tiny, e, 1), 0.0)
        s = np.where(t < 0, np.where(a > tiny, np.clip(-c / np.where(a > tiny, a, 1), 0, 1), 0),
                     np.where(t > 1, np.where(a > tiny,
                                              np.clip((b - c) / np.where(a > tiny, a, 1), 0, 1),
                                              0), s))
    t = np.clip(t, 0, 1)
    p = a0 + s[..., None] * d1
    q = b0 + t[..., None] * d2
    return np.linalg.norm(p - q, axis=-1)


@dataclass(frozen=True)
class _Broad:
    """The broad phase at M samples: lower bounds ``d`` (M, G, P), the joint ``frames``, the
    samples ``rows`` whose parts' capsules refined the bound, the body."""

    d: np.ndarray
    frames: list[np.ndarray]
    rows: np.ndarray
    body: Any


def _timed(method: Callable) -> Callable:
    """Add the method's wall time to its check's ``elapsed_s`` (outermost calls only)."""
    @functools.wraps(method)
    def wrapper(self: PersonCheck, *args: Any, **kwargs: Any) -> Any:
        if self._busy:
            return method(self, *args, **kwargs)
        self._busy = True
        t0 = time.perf_counter()
        try:
            return method(self, *args, **kwargs)
        finally:
            self.elapsed_s += time.perf_counter() - t0
            self._busy = False
    return wrapper


class PersonCheck:
    """The person check of one run: the robot's parts (``kin``, an ArmKinematics, with the
    task's held object), the ``person``, the task's contact zone (from ``index``, the
    demonstrations, for the approach direction) and ``params`` (TaskParams). ``elapsed_s``:
    the wall time spent in the check so far (its share of a run's time)."""

    def __init__(self, kin: Any, params: Any, index: Any, person: Person) -> None:
        self.elapsed_s = 0.0
        self._busy = False
        t0 = time.perf_counter()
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
        self.elapsed_s = time.perf_counter() - t0
        log.info("person check: %s (%s), keep-out margin %g m, near the face (%g m) at most "
                 "%g m/s, contact zone %s", person.source, ", ".join(PARTS),
                 self.limits.keep_out_margin_m, self.limits.near_face_radius_m,
                 self.limits.near_face_speed_mps,
                 "none" if self.zone is None else
                 f"{self.zone.name} (radius {self.limits.contact_zone_radius_m:g} m, cone "
                 f"{self.limits.contact_cone_deg:g}°)")

    # -- distances --

    def bounds(self, Q_rad: np.ndarray, T_base_head: np.ndarray,
               reach_m: float | None = None) -> _Broad:
        """Broad phase at M samples: lower bounds (M, G, P) and what the narrow phase needs;
        the parts' capsules refine the bound of the pairs whose coarse bound is under
        ``reach_m`` (default: the larger of the near-face radius and the exact reach)."""
        robot = self.robot
        frames = robot.joint_frames(Q_rad)
        body = body_pose(self.person.body, T_base_head)
        # the head ellipsoid inside a capsule along its longest axis
        axes = body.head_semi_axes_m
        k = int(np.argmax(axes))
        head_r = float(np.max(np.delete(axes, k)))
        half = body.head_R[:, :, k] * (axes[k] - head_r)
        A = np.concatenate([(body.head_p_m - half)[:, None], body.capsule_a_m], axis=1)
        B = np.concatenate([(body.head_p_m + half)[:, None], body.capsule_b_m], axis=1)
        radii = np.concatenate([[head_r], body.capsule_radius_m])
        # the coarsest bound first: one sphere per joint for the parts moving with it
        reach = (max(self.limits.near_face_radius_m, self.reach_m) if reach_m is None
                 else reach_m)
        d_group = (point_segment_distance(robot.group_centres(frames)[:, :, None], A[:, None],
                                          B[:, None])
                   - robot.group_radius_m[None, :, None] - radii[None, None, :])
        d = d_group[:, robot.part_group]
        rows = np.flatnonzero((d_group < reach).any(axis=(1, 2)))
        if rows.size:
            # the parts' capsules at the samples where a sphere is within reach of a decision
            a, b = robot.bound_ends(frames, rows)
            sub = d[rows]
            m, g, j = np.nonzero(sub < reach)
            sub[m, g, j] = (segment_distance(a[m, g], b[m, g], A[rows[m], j], B[rows[m], j])
                            - robot.radius_m[g] - radii[j])
            d[rows] = sub
        return _Broad(d, frames, rows, body)

    def motion_m(self, Q_rad: np.ndarray, T_base_head: np.ndarray, q0_rad: np.ndarray,
                 T0_base_head: np.ndarray) -> np.ndarray:
        """How far (at most) any robot part or body point moved between ``q0_rad``,
        ``T0_base_head`` and each of ``Q_rad`` (M, 7), ``T_base_head`` (M, 7) [m]: joint
        changes times their levers, plus the head's travel and its turn times the body's
        extent. Two configurations' pair distances differ by no more than this."""
        dots = np.abs(np.sum(T_base_head[..., 3:] * T0_base_head[..., 3:], axis=-1))
        turn = 2.0 * np.arccos(np.minimum(1.0, dots))
        return (np.abs(Q_rad - q0_rad) @ self.robot.lever_m
                + np.linalg.norm(T_base_head[..., :3] - T0_base_head[..., :3], axis=-1)
                + self._body_lever_m * turn)

    def strided_bounds(self, Q_rad: np.ndarray, T_base_head: np.ndarray,
                       reach_m: float | None = None) -> _Broad:
        """:meth:`bounds` at every :data:`STRIDE`-th sample; the samples between keep the
        better of their neighbours' bounds less the motion since (:meth:`motion_m`), and are
        computed themselves only where that falls within reach of a decision."""
        M = len(Q_rad)
        reach = max(self.limits.near_face_radius_m, self.reach_m) if reach_m is None else reach_m
        if M <= 2 * STRIDE:
            return self.bounds(Q_rad, T_base_head, reach)
        knots = np.unique(np.r_[np.arange(0, M, STRIDE), M - 1])
        at = self.bounds(Q_rad[knots], T_base_head[knots], reach)
        lo = np.searchsorted(knots, np.arange(M), side="right") - 1
        hi = np.minimum(lo + 1, len(knots) - 1)
        d = np.maximum(
            at.d[lo] - self.motion_m(Q_rad, T_base_head, Q_rad[knots[lo]],
                                     T_base_head[knots[lo]])[:, None, None],
            at.d[hi] - self.motion_m(Q_rad, T_base_head, Q_rad[knots[hi]],
                                     T_base_head[knots[hi]])[:, None, None])
        d[knots] = at.d
        redo = np.setdiff1d(np.flatnonzero(d.min(axis=(1, 2)) < reach), knots)
        if redo.size:
            d[redo] = self.bounds(Q_rad[redo], T_base_head[redo], reach).d
        return _Broad(d, self.robot.joint_frames(Q_rad), np.arange(M),
                      body_pose(self.person.body, T_base_head))

    def distances(self, Q_rad: np.ndarray, T_base_head: np.ndarray, exact_within_m: float):
        """Distances (M, G, P): exact (coal) where the bound is under ``exact_within_m``, the
        bound elsewhere; the head's nearest point (M, G, 3) in ``base`` where measured (NaN
        elsewhere)."""
        import coal

        broad = self.strided_bounds(Q_rad, T_base_head)
        d, body = broad.d, broad.body
        witness = np.full(d.shape[:2] + (3,), np.nan)
        near = np.argwhere(d < exact_within_m)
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
    def step_clear(self, q_rad: np.ndarray, T_base_head: np.ndarray) -> bool:
        """Whether joints ``q_rad`` (7,) keep the keep-out margin from the person whose head is
        at ``T_base_head`` (7,) (the contact zone allowed, as on the output samples)."""
        margin = self.limits.keep_out_margin_m
        if self._clear_at is not None:
            # since the last full answer, neither the arm nor the body moved enough to close
            # the clearance it found down to the margin
            q0, T0, clear0 = self._clear_at
            if clear0 - float(self.motion_m(q_rad, T_base_head, q0, T0)) >= margin:
                return True
        clearance = float(self.bounds(q_rad[None], T_base_head[None], margin).d.min())
        if clearance >= margin:
            self._clear_at = (np.array(q_rad), np.array(T_base_head), clearance)
            return True
        report = self.check(np.zeros(1), q_rad[None], T_base_head[None],
                            np.zeros(1), exact_within_m=margin, speeds=False)
        return not bool(report.keep_out[0])

    # -- the output samples --

    @_timed
    def check(self, t_s: np.ndarray, Q_rad: np.ndarray, T_base_head: np.ndarray,
              t_plan_s: np.ndarray | None = None, exact_within_m: float | None = None,
              speeds: bool = True) -> PersonReport:
        """The check at M output samples: times ``t_s`` (M,), joints ``Q_rad`` (M, 7), head used
        ``T_base_head`` (M, 7)."""
        lim = self.limits
        reach = self.reach_m if exact_within_m is None else exact_within_m
        broad, witness = self.distances(Q_rad, T_base_head, reach)
        # (bounds refined up to the near-face radius: "near the face" is decided on them)
        d = broad.d
        M = len(t_s)
        M_tool = self.robot.tool_placement(Q_rad, broad.frames)
        tp = self.params.task_point_ee
        p_task = np.einsum("mij,j->mi", M_tool[:, :3, :3], tp) + M_tool[:, :3, 3]
        T_head_base = pose_inv(T_base_head)
        allowed = np.zeros(d.shape[:2], dtype=bool)
        if self.zone is not None:
            apex = self.zone.centre_head_m - CONE_APEX_BACK_M * self.zone.approach_head
            v = transform_point(T_head_base, p_task) - apex
            dist = np.linalg.norm(v, axis=1)
            in_cone = (np.einsum("mi,i->m", v, self.zone.approach_head)
                       >= cone_cos(lim) * dist)
            w_head = transform_point(T_head_base[:, None], witness)
            at_zone = (np.linalg.norm(w_head - self.zone.centre_head_m, axis=2)
                       <= lim.contact_zone_radius_m)
            allowed = self._held[None, :] & at_zone & in_cone[:, None]
        checked = d.copy()
        checked[:, :, 0] = np.where(allowed, np.inf, d[:, :, 0])
        names = np.array(self.robot.names)
        distance_m = d.min(axis=1)
        checked_m = checked.min(axis=1)
        nearest = names[np.argmin(checked, axis=1)]
        keep_out = checked_m.min(axis=1) < lim.keep_out_margin_m
        near_face = d[:, :, 0].min(axis=1) <= lim.near_face_radius_m
        tool_speed = np.zeros(M)
        closing = np.zeros(M)
        if speeds and M > 1:
            tool_speed = np.maximum(_speed(t_s, p_task), _speed(t_s, M_tool[:, :3, 3]))
            face = transform_point(T_base_head, self.params.task_point_head)
            gap = np.linalg.norm(p_task - face, axis=1)
            closing = np.maximum(0.0, -np.gradient(gap, t_s))
        cap = lim.near_face_speed_mps + SPEED_TOL_MPS
        too_fast = near_face & ((tool_speed > cap) | (closing > cap))
        first = _first(t_s, checked, keep_out, too_fast, tool_speed, closing, names, lim)
        return PersonReport(t_s, distance_m, checked_m, nearest, np.asarray(allowed.any(axis=1)),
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
                                    lim.near_face_radius_m + NEAR_SLACK_M)
        near = broad.d[:, :, 0].min(axis=1) <= lim.near_face_radius_m + NEAR_SLACK_M
        M_tool = self.robot.tool_placement(q_knots_rad, broad.frames)
        p_tool = M_tool[:, :3, 3]
        p_task = np.einsum("mij,j->mi", M_tool[:, :3, :3], self.params.task_point_ee) + p_tool
        rel = p_task - transform_point(T_base_head, self.params.task_point_head)
        step = np.max([np.linalg.norm(np.diff(x, axis=0), axis=1)
                       for x in (p_tool, p_task, rel)], axis=0)
        seg_near = near[:-1] | near[1:]
        return np.where(seg_near, step / (SPEED_CAP_SHARE * lim.near_face_speed_mps), 0.0)


def _speed(t_s: np.ndarray, p: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.gradient(p, t_s, axis=0), axis=1)


def _first(t_s, checked, keep_out, too_fast, tool_speed, closing, names, lim) -> Violation | None:
    bad = np.flatnonzero(keep_out | too_fast)
    if not bad.size:
        return None
    i = int(bad[0])
    if keep_out[i]:
        g, j = np.unravel_index(int(np.argmin(checked[i])), checked[i].shape)
        return Violation("keep-out", float(t_s[i]), str(names[g]), PARTS[j],
                         float(checked[i, g, j]), lim.keep_out_margin_m)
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
    """The task's contact zone with the approach direction of its demonstrations: the mean
    direction, in the ``head`` frame, from the zone centre to the tool's task point over each
    demonstration's samples within the near-face radius of it."""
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
    u = (v[use] / dist[use][:, None]).mean(axis=0)
    n = float(np.linalg.norm(u))
    approach = u / n if n > 1e-9 else quat_to_matrix(np.array([0, 0, 0, 1.0]))[:, 0]
    log.info("contact zone %s at %s m (head frame), demonstrated approach direction %s",
             name, np.round(centre, 3).tolist(), np.round(approach, 3).tolist())
    return ContactZone(name, centre, approach)
