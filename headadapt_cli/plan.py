"""The adapted execution as data: the :class:`Plan` (one row per control step) and the bits of its
``flags`` column, shared by the control loop that fills it and everything that reads it (metrics,
outputs, report)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from headadapt_cli.geometry import pose_interp

#: bits of the ``flags`` column (the plan's, and trajectory.parquet's per output sample)
FLAG_UNREACHABLE = 1   # IK did not reach the step's target within tolerance
FLAG_PHASE_HOLD = 2    # the phase advanced less than a full step (held or slowed)
FLAG_LAGGING = 4       # even holding the phase was too fast: the arm moved at its limits
FLAG_HEAD_STALE = 8    # the head sample used is older than ``max_gap_s``
FLAG_DENSIFIED = 16    # poses were inserted between the previous target and this one
FLAG_KEEP_OUT = 32     # inside the person's keep-out margin (holding the phase did not avoid it)
FLAG_TOO_FAST = 64     # output samples only: faster than the near-face speed cap
FLAG_NAMES = {FLAG_UNREACHABLE: "unreachable", FLAG_PHASE_HOLD: "phase_hold",
              FLAG_LAGGING: "lagging", FLAG_HEAD_STALE: "head_stale",
              FLAG_DENSIFIED: "densified", FLAG_KEEP_OUT: "keep_out"}


@dataclass(frozen=True)
class Plan:
    """The adapted execution, one waypoint per control step.

    ``t_s`` (K,) [s]; ``phase`` (K,); ``q_arm_rad`` (K, n); ``T_base_ee_target``,
    ``T_base_head`` (head used), ``T_head_ee_demo`` (K, 7); ``tf``, ``d_m`` (K,);
    ``selected`` and ``weights`` (K, k); ``flags`` (K,) bit set of FLAG_*; IK residuals
    ``ik_pos_err_m``, ``ik_rot_err_rad`` (K,), the worst over the step's densified poses, of which
    ``inserted`` (K,) were added; ``gripper_pct`` (K, 2); ``completed`` whether the
    phase reached 1 within ``max_duration_factor`` demonstration lengths.
    """

    t_s: np.ndarray
    phase: np.ndarray
    q_arm_rad: np.ndarray
    T_base_ee_target: np.ndarray
    T_base_head: np.ndarray
    T_head_ee_demo: np.ndarray
    tf: np.ndarray
    d_m: np.ndarray
    selected: np.ndarray
    weights: np.ndarray
    flags: np.ndarray
    ik_pos_err_m: np.ndarray
    ik_rot_err_rad: np.ndarray
    gripper_pct: np.ndarray
    inserted: np.ndarray
    completed: bool

    def sample(self, knot: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Head used, demonstrated ``T_head_ee`` and target at fractions ``u`` past ``knot``."""
        j = np.minimum(knot + 1, len(self.t_s) - 1)

        def at(T: np.ndarray) -> np.ndarray:
            # rows by take: the same rows as indexing with ``knot``, several times faster
            return pose_interp(T.take(knot, axis=0), T.take(j, axis=0), u)

        return at(self.T_base_head), at(self.T_head_ee_demo), at(self.T_base_ee_target)
