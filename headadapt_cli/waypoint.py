"""Waypoint construction: the adapted target at a phase for a head pose (selection, eq. 2, and
transfer, eqs. 3–10), the look-ahead that computes the coming steps' waypoints in one batch, and
the densification between two successive targets (METHOD.md step 7). Frames ``base``, ``head``,
``ee``; units m, rad."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from headadapt_cli.geometry import pose_interp, quat_mean
from headadapt_cli.index import DemoIndex, select
from headadapt_cli.tasks import TaskParams
from headadapt_cli.transfer import adapt_waypoint, head_relative

#: at most this many poses per control step between two targets: a jump of the target (a head
#: far away) costs bounded work, its steps then longer than ``densify_step_m``/``_rad``
MAX_DENSIFY_POSES = 100


@dataclass(frozen=True)
class Waypoint:
    """The adapted target at one phase for one head pose (frames ``base``, ``head``)."""

    T_base_ee_target: np.ndarray
    T_head_ee_demo: np.ndarray
    q_posture_rad: np.ndarray
    gripper_pct: np.ndarray
    tf: float
    d_m: float
    ids: np.ndarray
    weights: np.ndarray


@dataclass(frozen=True)
class WaypointBatch:
    """The waypoints of M successive steps as arrays, row m being :class:`Waypoint` m's fields:
    ``T_base_ee_target``, ``T_head_ee_demo`` (M, 7), ``q_posture_rad`` (M, n), ``gripper_pct``
    (M, A), ``tf``, ``d_m`` (M,), ``ids``, ``weights`` (M, k)."""

    T_base_ee_target: np.ndarray
    T_head_ee_demo: np.ndarray
    q_posture_rad: np.ndarray
    gripper_pct: np.ndarray
    tf: np.ndarray
    d_m: np.ndarray
    ids: np.ndarray
    weights: np.ndarray

    def __len__(self) -> int:
        return len(self.tf)

    def __getitem__(self, m: int) -> Waypoint:
        return Waypoint(self.T_base_ee_target[m], self.T_head_ee_demo[m], self.q_posture_rad[m],
                        self.gripper_pct[m], float(self.tf[m]), float(self.d_m[m]),
                        self.ids[m], self.weights[m])


def waypoint_batch(index: DemoIndex, phases: np.ndarray, T_base_head_now: np.ndarray,
                   params: TaskParams, current: int | None = None) -> WaypointBatch:
    """Select (eq. 2) and transfer (eqs. 3–10) demonstration waypoints for M successive steps
    at phases ``phases`` (M,) with head poses ``T_base_head_now`` (M, 7), vectorised over the
    steps; ``current`` is the demonstration chosen before (for the hysteresis)."""
    phases = np.atleast_1d(np.asarray(phases, dtype=float))
    heads_now = np.atleast_2d(T_base_head_now)
    demo_heads = index.heads_at_phase(phases)                            # (N, M, 7)
    selection = select(demo_heads, heads_now, params.beta_m_per_rad, params.knn_k, current,
                       params.hysteresis_m)
    ids, weights = selection.ids, selection.weights                      # (M, k)
    heads, ees, qs, grippers = index.at_phase(phases, ids, demo_heads)
    T_head_ee = head_relative(ees, heads)
    targets, tf, d_m = adapt_waypoint(ees, heads, heads_now[:, None], params.tf_slope_per_m,
                                      params.tf_midpoint_m, params.task_point_ee,
                                      params.task_point_head, T_head_ee)
    if ids.shape[1] == 1:
        target, rel = targets[:, 0], T_head_ee[:, 0]
    else:
        target = np.concatenate([np.einsum("mk,mki->mi", weights, targets[..., :3]),
                                 quat_mean(targets[..., 3:], weights)], axis=-1)
        rel = np.concatenate([np.einsum("mk,mki->mi", weights, T_head_ee[..., :3]),
                              quat_mean(T_head_ee[..., 3:], weights)], axis=-1)
    q_posture = np.einsum("mk,mki->mi", weights, qs[..., index.robot.arm_slice(index.arm)])
    gripper = np.einsum("mk,mki->mi", weights, grippers)
    tf_mean, d_mean = np.sum(weights * tf, axis=1), np.sum(weights * d_m, axis=1)
    return WaypointBatch(target, rel, q_posture, gripper, tf_mean, d_mean, ids, weights)


def waypoint_at(index: DemoIndex, phase: float, T_base_head_now: np.ndarray, params: TaskParams,
                current: int | None = None) -> Waypoint:
    """:func:`waypoint_batch` for one step."""
    return waypoint_batch(index, np.array([phase]), T_base_head_now[None], params, current)[0]


class Lookahead:
    """Waypoints of the coming steps computed in one vectorised batch, assuming the phase keeps
    its full advance ``phase_step`` per step; a batch is dropped as soon as a step deviates (a
    phase hold, another choice of demonstration). Batches grow while they hold and shrink after a
    miss. ``heads`` (N + 1, 7) is the head pose of every control step up to ``last_step``."""

    def __init__(self, index: DemoIndex, heads: np.ndarray, params: TaskParams,
                 phase_step: float, last_step: int, largest: int = 256) -> None:
        self.index, self.heads, self.params = index, heads, params
        self.phase_step, self.last_step = phase_step, last_step
        self.start, self.phase0 = 0, -1.0
        self.current: int | None = None
        self.batch: WaypointBatch | None = None
        self.phases = np.zeros(0)
        self.size, self.largest = 16, largest

    def get(self, step: int, phase: float, current: int | None) -> tuple[Waypoint, float]:
        """The waypoint of step ``step`` with full advance from ``phase``, and its phase."""
        batch, phases, k = self.ahead(step, phase, current)
        return batch[k], float(phases[k])

    def ahead(self, step: int, phase: float, current: int | None
              ) -> tuple[WaypointBatch, np.ndarray, int]:
        """The batch holding step ``step`` (full advance from ``phase``, demonstration
        ``current`` before it), its phases, and the row of step ``step``: the rows after it
        are the next steps', as long as each takes the full advance."""
        k = step - self.start
        batch = self.batch
        if batch is None or not (0 <= k < len(batch) and self._phase_before(k) == phase
                                 and self._current(k) == current):
            if batch is not None and 0 <= k < len(batch):
                self.size = max(4, self.size // 4)   # the plan deviated: smaller next time
            steps = np.arange(step, min(step + self.size, self.last_step + 1))
            self.phases = np.minimum(1.0, phase + (steps - step + 1) * self.phase_step)
            batch = self.batch = waypoint_batch(self.index, self.phases, self.heads[steps],
                                                self.params, current)
            self.start, self.phase0, self.current, k = step, phase, current, 0
            self.size = min(self.largest, self.size * 2)
        return batch, self.phases, k

    def _phase_before(self, k: int) -> float:
        return self.phase0 if k == 0 else float(self.phases[k - 1])

    def _current(self, k: int) -> int | None:
        assert self.batch is not None
        return self.current if k == 0 else int(self.batch.ids[k - 1, 0])


def densify(T0: np.ndarray, T1: np.ndarray, step_m: float, step_rad: float) -> np.ndarray:
    """Poses from ``T0`` (excluded) to ``T1`` (included), no step above the given sizes, at
    most :data:`MAX_DENSIFY_POSES` of them (longer steps then)."""
    dist_m = math.dist(T0[:3].tolist(), T1[:3].tolist())
    dot = min(1.0, abs(float(T0[3:] @ T1[3:])))
    angle_rad = 2.0 * math.acos(dot)
    steps = max(dist_m / step_m, angle_rad / step_rad)
    n = max(1, math.ceil(steps)) if steps < MAX_DENSIFY_POSES else MAX_DENSIFY_POSES
    return pose_interp(T0, T1, np.arange(1, n + 1) / n) if n > 1 else T1[None]
