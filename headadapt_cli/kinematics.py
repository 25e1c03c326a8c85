"""Arm kinematics on a URDF with pinocchio: model loading, FK, IK (collision.py loads the same
URDF's collision geometry for the person check).

One :class:`ArmKinematics` serves one arm of a :class:`~headadapt_cli.robot.RobotSpec` (Baxter's
``left``/``right``, a single-arm robot's ``arm``): the URDF is loaded once per ``(file, arm, tool
frame)`` and reduced to the arm's n chain joints (Baxter: the seven ``<arm>_s0 … <arm>_w2``; all
other joints locked at their neutral value). Joints the URDF declares continuous are modelled as
revolute within ``CONTINUOUS_SPAN_RAD`` of the neutral posture, so every joint is one angle;
:meth:`ArmKinematics.unwrap` removes a log's 2π wraps. Every pose is ``T_base_<frame>``, expressed
in the robot's base frame (Baxter's ``base``), as a ``(7,)`` array ``x, y, z`` [m], ``qx, qy, qz,
qw``; joint vectors are ``(n,)`` [rad] in the arm's ``joint_names`` order.

With 7 joints the posture pull below acts in the null space (the self-motion); with 6 there is
none, and the tracking warm start keeps the solution on the demonstrated branch; with fewer than 6
(SO-101's five) the position is held and the orientation fitted in weighted least squares
(``UNDERACTUATED_ROT_WEIGHT_M_PER_RAD``), ``ok`` deciding on the position alone.

Inverse kinematics is Gauss–Newton / damped least squares on the 6-D pose error ``e`` (position
[m] and rotation vector ``log3(R_target Rᵀ)`` [rad], both in ``base`` axes) with the frame Jacobian
``J`` in ``LOCAL_WORLD_ALIGNED`` axes. One step::

    z  = k · (q_posture − q)  [+ a push away from joint limits, when tracking]
    dq = Jᵀ (J Jᵀ + λ I)⁻¹ e  +  (z − Jᵀ (J Jᵀ + λ_p I)⁻¹ J z)
    λ  = λ₀ + c‖e‖²  (vanishes at the solution),  λ_p = max(λ, 1e-5)

The first term is the least-norm pose correction; the second is the posture pull with what ``J``
sees removed: motion in the null space of ``J`` (the 7th degree of freedom, elbow/wrist
self-motion) plus, through the stiffer ``λ_p``, motion along directions that ``J`` barely sees
near a singularity, where the posture says which branch to continue on. The posture is thus met
in the self-motion, never at the cost of the pose. Its motion over one solve is bounded by a
budget (``posture_step_rad``); once spent, or when posture and pose disagree, the steps are pure
Newton, so a converging solve ends within ~1e-5 m / 1e-4 rad. Steps are capped in size and kept
inside the joint limits by clamping the joints that would leave them and re-solving with the
others (a small active set), so a joint that reaches a limit does not stall the task. A solve
stops once the pose is that close and the next step is negligible, or when it stalls; the result
is ``ok`` within the caller's tolerance (default 1 mm, 0.01 rad). An unreachable target gives
``ok=False`` with the residual of the closest configuration found, never an exception.
The iteration runs compiled, on the arm's chain as plain arrays (:mod:`headadapt_cli.chain`:
forward kinematics, Jacobian and the whole solve in one call; numba, compiled once on first use
and cached on disk).

Tracking (:meth:`ArmKinematics.solve_path`, :class:`PathTracker`) seeds each waypoint with the
previous solution plus a predicted change. Known limit: a path that passes through the wrist
singularity (``w1`` = 0) at another moment than the demonstrated posture may continue on the
other wrist branch — smoothly, without a jump, but away from the posture.
"""

from __future__ import annotations

import functools
import logging
import math
import os
import pathlib
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from headadapt_cli.errors import InputError
from headadapt_cli.geometry import (
    join_last,
    matrix_to_quat,
    quat_normalize,
    quat_rotate,
    quat_to_matrix,
)
from headadapt_cli.robot import ArmSpec, RobotSpec, baxter_robot

if TYPE_CHECKING:
    from headadapt_cli.chain import ChainSolver

Array = NDArray[np.float64]

log = logging.getLogger(__name__)

# Solver constants. Fine tolerances are where a converging solve stops (well below the defaults
# that decide ``ok``); the damping floor is in the units of J Jᵀ (m², rad²).
FINE_POS_M = 1e-5
FINE_ROT_RAD = 1e-4
STEP_DONE_RAD = 1e-3         # a solve within the fine tolerances ends when its next step is smaller
MAX_STEP_RAD = 0.5           # largest change of any joint in one step
DAMPING_FLOOR = 1e-8         # λ₀
DAMPING_GAIN = 0.1           # c in λ = λ₀ + c‖e‖²
POSTURE_GAIN = 0.5           # k: share of the way to the posture taken per step
ROT_WEIGHT_M_PER_RAD = 0.1   # weight of rotation against position when comparing residuals
POSTURE_DAMPING = 1e-5       # [m²]: directions with singular value below ~1e-2 follow the posture
PREDICT_POSTURE_SHARE = 0.5  # share of the posture's change in a tracking step's seed
LIMIT_MARGIN = 0.08          # fraction of a joint's range near each limit where it is pushed back
LIMIT_GAIN = 0.05            # push [rad] per step at the limit
#: an arm of fewer than 6 joints holds the position and fits the orientation in weighted least
#: squares, each radian of rotation error counting as this many metres of position error
UNDERACTUATED_ROT_WEIGHT_M_PER_RAD = 0.02
#: seeds a cold solve of such an arm tries after one holds the position, for the orientation
UNDERACTUATED_EXTRA_SEEDS = 3
#: a continuous joint is modelled as revolute within ± this of its neutral value [rad]
CONTINUOUS_SPAN_RAD = 2.0 * math.pi


def default_urdf_path() -> pathlib.Path:
    """The Baxter URDF shipped by the ``example-robot-data`` package."""
    return baxter_robot().urdf_path


def camera_frame(arm: str) -> str:
    """Baxter's wrist camera's link frame: ``<arm>_hand_camera_link``."""
    frame = baxter_robot().arm(arm).camera_frame
    assert frame is not None
    return frame


@dataclass(frozen=True)
class IKResult:
    """One IK answer: ``q_rad`` (n,) in the arm's ``joint_names`` order, ``ok`` if within tolerance,
    the residual ``pos_err_m`` [m] / ``rot_err_rad`` [rad] of ``q_rad``, and the steps used."""

    q_rad: Array
    ok: bool
    pos_err_m: float
    rot_err_rad: float
    iterations: int


@dataclass(frozen=True)
class ChainedIK:
    """The answers of :meth:`ArmKinematics.solve_chained`, one row per target: ``q_rad``
    (B, n), ``ok``, ``pos_err_m`` [m], ``rot_err_rad`` [rad], ``iterations`` (B,), each as
    :class:`IKResult`'s."""

    q_rad: Array
    ok: NDArray[np.bool_]
    pos_err_m: Array
    rot_err_rad: Array
    iterations: NDArray[np.int64]


# --- model loading ------------------------------------------------------------------------------

@contextmanager
def _captured_stderr() -> Iterator[list[str]]:
    """Collect what C++ code writes to file descriptor 2 (the URDF parser reports there)."""
    lines: list[str] = []
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        saved = os.dup(2)
        os.dup2(tmp.fileno(), 2)
        try:
            yield lines
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            lines.extend(tmp.read().decode("utf-8", "replace").splitlines())


@dataclass(frozen=True)
class _ArmModel:
    """A reduced pinocchio model of one arm and what the solver needs from it."""

    model: Any
    joint_names: tuple[str, ...]
    q_index: tuple[int, ...]      # model q index of each joint, in joint_names order
    lower_rad: Array
    upper_rad: Array
    velocity_limit_rad_s: Array
    continuous: NDArray[np.bool_]  # joints the URDF declares continuous (modelled revolute)
    tool_frame: str
    tool_id: int
    R_world_base: Array           # the base frame in the model's root frame (fixed)
    p_world_base: Array


def _revolute_continuous(text: str, joints: tuple[str, ...],
                         centre_rad: tuple[float, ...]) -> tuple[str, tuple[str, ...]]:
    """The URDF text with the chain's continuous joints made revolute, limited to
    ``CONTINUOUS_SPAN_RAD`` either side of ``centre_rad`` (pinocchio models a continuous joint by
    cos/sin, two q values; the solver needs one angle per joint). Returns the text (unchanged
    when no chain joint is continuous) and the joints changed."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.fromstring(text)
    except ET.ParseError:
        return text, ()          # pinocchio's parser names the problem
    centre = dict(zip(joints, centre_rad, strict=True))
    changed = []
    for el in root.iter("joint"):
        name = el.get("name", "")
        if name in centre and el.get("type") == "continuous":
            c = centre[name] if math.isfinite(centre[name]) else 0.0
            el.set("type", "revolute")
            lim = el.find("limit")
            if lim is None:
                lim = ET.SubElement(el, "limit", {"effort": "1", "velocity": "1"})
            lim.set("lower", repr(c - CONTINUOUS_SPAN_RAD))
            lim.set("upper", repr(c + CONTINUOUS_SPAN_RAD))
            changed.append(name)
    if not changed:
        return text, ()
    return ET.tostring(root, encoding="unicode"), tuple(changed)


@functools.lru_cache(maxsize=16)
def _load_arm(path: str, mtime_ns: int, base_frame: str, arm: str, names: tuple[str, ...],
              tool: str, q_neutral: tuple[float, ...]) -> _ArmModel:
    """Load ``path`` and reduce it to the chain ``names`` of ``arm``; cached (``mtime_ns`` makes
    an edited file reload)."""
    import pinocchio as pin

    try:
        text = pathlib.Path(path).read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"cannot read URDF: {err}", path=path) from err
    text, continuous = _revolute_continuous(text, names, q_neutral)
    if continuous:
        log.debug("%s: continuous joint(s) %s modelled as revolute within ±%.3g rad of the "
                  "neutral posture", path, ", ".join(continuous), CONTINUOUS_SPAN_RAD)
    with _captured_stderr() as parser_lines:
        problem: ValueError | RuntimeError | None
        try:
            full = pin.buildModelFromXML(text)
        except (ValueError, RuntimeError) as err:
            problem = err
        else:
            problem = None
    if problem is not None:
        detail = next((ln.strip() for ln in parser_lines if "Error" in ln and "=" in ln), "")
        raise InputError("not a valid URDF model" + (f" ({detail})" if detail else ""),
                         path=path) from problem

    missing = [n for n in names if not full.existJointName(n)]
    if missing:
        raise InputError(f"no {arm} arm: joint(s) {', '.join(missing)} missing", path=path)
    missing_frames = [f for f in (base_frame, tool) if not full.existFrame(f)]
    if missing_frames:
        raise InputError(f"frame(s) {', '.join(missing_frames)} missing", path=path)

    keep = set(names)
    lock = [full.getJointId(n) for n in full.names[1:] if n not in keep]
    model = pin.buildReducedModel(full, lock, pin.neutral(full))
    for n in names:
        jid = model.getJointId(n)
        if model.nqs[jid] != 1 or model.nvs[jid] != 1:
            raise InputError(f"joint {n} is not a revolute/prismatic joint with limits", path=path)
    if model.nq != len(names):
        raise InputError(f"{arm} arm has {model.nq} degrees of freedom, expected {len(names)} "
                         f"(joints {', '.join(names)})", path=path)
    q_index = tuple(int(model.idx_qs[model.getJointId(n)]) for n in names)
    idx = list(q_index)
    lower = np.array(model.lowerPositionLimit)[idx]
    upper = np.array(model.upperPositionLimit)[idx]
    vel = np.array(model.velocityLimit)[idx]
    for n, lo, hi, v in zip(names, lower, upper, vel, strict=True):
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            raise InputError(f"joint {n} has no usable position limits ({lo}, {hi})", path=path)
        if not (np.isfinite(v) and v > 0):
            raise InputError(f"joint {n} has no usable velocity limit ({v})", path=path)

    base = model.frames[model.getFrameId(base_frame)]
    if base.parentJoint != 0:
        raise InputError(f"frame {base_frame} moves with the {arm} arm", path=path)
    R_wb = np.array(base.placement.rotation)
    p_wb = np.array(base.placement.translation)
    return _ArmModel(model=model, joint_names=names, q_index=q_index, lower_rad=lower,
                     upper_rad=upper, velocity_limit_rad_s=vel,
                     continuous=np.array([n in continuous for n in names]), tool_frame=tool,
                     tool_id=int(model.getFrameId(tool)), R_world_base=R_wb,
                     p_world_base=p_wb)


# --- the arm ------------------------------------------------------------------------------------

class ArmKinematics:
    """FK and IK of one arm of a robot (any chain of n revolute/prismatic joints) with poses in
    the robot's base frame.

    ``robot``: a :class:`~headadapt_cli.robot.RobotSpec` and ``arm`` the name of one of its arms
    (``None``: its first); or, as shorthand, the name of one of Baxter's arms (``"left"``,
    ``"right"``) for the default robot. ``urdf`` replaces the robot's URDF file, ``tool_frame``
    the arm's tool frame. Raises :class:`InputError` for a URDF that cannot be loaded or lacks the
    arm's joints or frames.
    """

    def __init__(self, robot: RobotSpec | str, arm: str | None = None, *,
                 urdf: str | os.PathLike[str] | None = None,
                 tool_frame: str | None = None) -> None:
        import pinocchio as pin

        if isinstance(robot, str):
            arm = robot
            robot = baxter_robot()
        if urdf is not None:
            robot = robot.with_urdf(pathlib.Path(urdf))
        path = robot.urdf_path
        if arm is not None and arm not in robot.arm_names:
            raise InputError(f"no {arm} arm: robot {robot.name}'s arms are "
                             f"{', '.join(robot.arm_names)}", path=path)
        spec: ArmSpec = robot.arm(arm)
        try:
            mtime_ns = path.stat().st_mtime_ns
        except OSError as err:
            raise InputError(f"cannot read URDF: {err.strerror}", path=path) from err
        if not path.is_file():
            raise InputError("URDF is not a file", path=path)
        tool = tool_frame if tool_frame is not None else spec.tool_frame
        am = _load_arm(str(path.resolve()), mtime_ns, robot.base_frame, spec.name,
                       spec.joint_names, tool, spec.q_neutral_rad)
        n = len(am.joint_names)
        self._am = am
        self._n = n
        self._pin = pin
        self._model = am.model
        self._data = am.model.createData()
        self._frame_ids: dict[str, int] = {am.tool_frame: am.tool_id}
        # The solver works in model q order; for Baxter this is the same as joint_names order.
        self._perm = np.asarray(am.q_index)
        self._identity_perm = bool(np.array_equal(self._perm, np.arange(n)))
        self._lo = np.array(am.lower_rad)
        self._hi = np.array(am.upper_rad)
        if not self._identity_perm:
            self._lo[self._perm] = am.lower_rad
            self._hi[self._perm] = am.upper_rad
        self._base_is_root = bool(np.allclose(am.R_world_base, np.eye(3), atol=0)
                                  and not am.p_world_base.any())
        self._mid = 0.5 * (self._lo + self._hi)
        self._half = 0.5 * (self._hi - self._lo)
        #: fewer than 6 joints: the rotation error is weighted (least squares), not cancelled
        self.underactuated = n < 6
        self._rot_w = UNDERACTUATED_ROT_WEIGHT_M_PER_RAD if self.underactuated else 1.0
        self.robot = robot
        self.spec = spec
        self.urdf_path = path
        self.arm = spec.name
        self.tool_frame = am.tool_frame
        self.joint_names = am.joint_names
        self.lower_rad = am.lower_rad.copy()
        self.upper_rad = am.upper_rad.copy()
        self.velocity_limit_rad_s = (np.array(spec.velocity_limit_rad_s)
                                     if spec.velocity_limit_rad_s is not None
                                     else am.velocity_limit_rad_s.copy())
        self.continuous = am.continuous.copy()
        #: the wrist camera's frame (z the optical axis), None if the robot description has none
        self.hand_camera_frame = spec.camera_frame
        for a in (self.lower_rad, self.upper_rad, self.velocity_limit_rad_s, self.continuous):
            a.flags.writeable = False

    @property
    def n_joints(self) -> int:
        """The arm's number of joints n (joint vectors are (n,))."""
        return self._n

    @property
    def base_frame(self) -> str:
        return self.robot.base_frame

    def hand_camera_poses(self, Q_rad: ArrayLike, camera_in_tool_m: ArrayLike) -> Array:
        """``T_base_cam`` (N, 7) at joints ``Q_rad`` (N, n): the robot's wrist camera frame, or,
        for an arm without one, a camera at ``camera_in_tool_m`` (3,) in the tool frame looking
        along the tool's z axis (a task's camera task point)."""
        if self.hand_camera_frame is not None:
            return self.fk_batch(Q_rad, frame=self.hand_camera_frame)
        T = self.fk_batch(Q_rad)
        T[:, :3] += quat_rotate(T[:, 3:], np.broadcast_to(np.asarray(camera_in_tool_m, float),
                                                         T[:, :3].shape))
        return T

    def accel_limit_rad_s2(self, accel_rad_s2: float) -> Array:
        """Per-joint acceleration limits (n,) [rad/s²]: the robot description's, else
        :func:`headadapt_cli.timing.accel_limits` of ``accel_rad_s2`` and the velocity limits."""
        from headadapt_cli.timing import accel_limits

        if self.spec.acceleration_limit_rad_s2 is not None:
            return np.array(self.spec.acceleration_limit_rad_s2)
        return accel_limits(self.velocity_limit_rad_s, accel_rad_s2)

    def q_neutral_rad(self) -> Array:
        """The arm's neutral posture (n,) [rad]: the robot description's, else mid-range."""
        q = np.array(self.spec.q_neutral_rad, dtype=float)
        mid = 0.5 * (self.lower_rad + self.upper_rad)
        return np.where(np.isfinite(q), q, mid)

    def unwrap(self, Q_rad: ArrayLike) -> Array:
        """Joint rows (N, n) [rad] with the continuous joints unwrapped (no 2π jumps between
        rows) and shifted by whole turns into their modelled range, nearest the neutral."""
        Q = np.array(Q_rad, dtype=float)
        if not self.continuous.any() or Q.ndim != 2 or len(Q) == 0:
            return Q
        two_pi = 2.0 * math.pi
        q0 = self.q_neutral_rad()
        for j in np.flatnonzero(self.continuous):
            col = Q[:, j]
            ok = np.isfinite(col)
            if not ok.any():
                continue
            v = np.unwrap(col[ok])
            v -= two_pi * round((float(v[0]) - q0[j]) / two_pi)
            col[ok] = v
        return Q

    # -- conversions between joint_names order and the model's q order --

    def _to_model(self, q_rad: ArrayLike) -> Array:
        q = np.array(q_rad, dtype=float)
        if q.shape[-1:] != (self._n,):
            raise ValueError(f"expected joint vectors of shape (..., {self._n}), got {q.shape}")
        if self._identity_perm:
            return q
        out = np.empty_like(q)
        out[..., self._perm] = q
        return out

    def _from_model(self, q: Array) -> Array:
        return q if self._identity_perm else q[..., self._perm]

    def _frame_id(self, frame: str | None) -> int:
        if frame is None:
            return self._am.tool_id
        fid = self._frame_ids.get(frame)
        if fid is None:
            if not self._model.existFrame(frame):
                raise InputError(f"frame {frame} missing", path=self.urdf_path)
            fid = self._frame_ids[frame] = int(self._model.getFrameId(frame))
        return fid

    def _target_world(self, T_base_target: ArrayLike) -> tuple[Array, Array]:
        """Targets ``(..., 7)`` in base → positions (..., 3) and rotations (..., 3, 3) in the
        model's root frame."""
        T = np.asarray(T_base_target, dtype=float)
        if T.shape[-1:] != (7,):
            raise ValueError(f"expected poses of shape (..., 7), got {T.shape}")
        if not np.all(np.isfinite(T)):
            raise ValueError("target poses contain NaN or infinity")
        R = quat_to_matrix(quat_normalize(T[..., 3:]))
        if not np.all(np.isfinite(R)):
            raise ValueError("target poses contain a zero quaternion")
        R_wb, p_wb = self._am.R_world_base, self._am.p_world_base
        return T[..., :3] @ R_wb.T + p_wb, R_wb @ R

    # -- forward kinematics --

    def fk(self, q_rad: ArrayLike, frame: str | None = None) -> Array:
        """``T_base_<frame>`` (7,) at joints ``q_rad`` (n,) [rad]; default frame: the tool."""
        return self.fk_batch(np.asarray(q_rad, dtype=float)[None, :], frame)[0]

    def fk_batch(self, Q_rad: ArrayLike, frame: str | None = None) -> Array:
        """``T_base_<frame>`` (N, 7) at joints ``Q_rad`` (N, n) [rad].

        The tool frame's is the compiled chain's (one call for all N) once the solver is
        built (adapt), else pinocchio's, one configuration at a time (ingest, which solves no
        IK, so loads no compiled code); the two agree to ~1e-15 (tests/test_chain.py)."""
        Q = self._to_model(np.atleast_2d(np.asarray(Q_rad, dtype=float)))
        fid = self._frame_id(frame)
        if fid == self._am.tool_id and "_solver" in self.__dict__:
            R, p = self._solver.fk(Q)
        else:
            pin = self._pin
            model, data = self._model, self._data
            n = Q.shape[0]
            p = np.empty((n, 3))
            R = np.empty((n, 3, 3))
            for i in range(n):
                pin.forwardKinematics(model, data, Q[i])
                M = pin.updateFramePlacement(model, data, fid)
                p[i] = M.translation
                R[i] = M.rotation
        if not self._base_is_root:
            R_wb, p_wb = self._am.R_world_base, self._am.p_world_base
            p = (p - p_wb) @ R_wb           # R_wbᵀ (p − p_wb), row-wise
            R = R_wb.T @ R
        return join_last(p, matrix_to_quat(R, orthonormal=True))

    # -- inverse kinematics --

    def _newton(self, q: Array, p_des: Array, R_des: Array, posture: Array | None, max_iter: int,
                pos_tol: float, rot_tol: float, posture_step: float, avoid_limits: bool
                ) -> tuple[Array, float, float, int]:
        """Iterate from ``q`` (model order, within limits) toward the target ``p_des`` (3,),
        ``R_des`` (3, 3) in the model's root frame; the posture (and joint-limit) pull moves any
        joint by at most ``posture_step`` [rad] in all, after which the steps are pure Newton.

        Returns the configuration, its position [m] / rotation [rad] residual and the steps taken.
        """
        q, pe, re, it = self._solver.newton(q, p_des, R_des, posture, max_iter, pos_tol,
                                            self._rot_tol(rot_tol), posture_step, avoid_limits)
        return q, pe, self._rot_residual(re), it

    def _rot_tol(self, rot_tol: float) -> float:
        """The rotation tolerance the solver stops on: none for an arm of fewer than 6 joints
        (the position held, the orientation fitted)."""
        return math.inf if self.underactuated else rot_tol

    def _rot_residual(self, re: float) -> float:
        """The solver's rotation residual unweighted (its error rows carry ``_rot_w``)."""
        return re / self._rot_w

    @functools.cached_property
    def _solver(self) -> ChainSolver:
        """The compiled solve on the chain from the model's root to the tool frame (model
        order), built on first use. An arm of fewer than 6 joints weights its rotation rows by
        ``_rot_w`` and has no fine rotation tolerance."""
        from headadapt_cli.chain import ChainSolver, chain_from_model, solver_constants

        under = self.underactuated
        constants = solver_constants(
            fine_pos_m=FINE_POS_M, fine_rot_rad=math.inf if under else FINE_ROT_RAD,
            step_done_rad=STEP_DONE_RAD, max_step_rad=MAX_STEP_RAD, damping_floor=DAMPING_FLOOR,
            damping_gain=DAMPING_GAIN, posture_gain=POSTURE_GAIN,
            rot_weight_m_per_rad=1.0 if under else ROT_WEIGHT_M_PER_RAD,
            posture_damping=POSTURE_DAMPING, limit_margin=LIMIT_MARGIN, limit_gain=LIMIT_GAIN)
        weights = np.array([1.0, 1.0, 1.0, self._rot_w, self._rot_w, self._rot_w])
        return ChainSolver(chain_from_model(self._model, self._am.tool_id), self._lo, self._hi,
                           constants, weights)

    def _target_one(self, T_base_target: ArrayLike) -> tuple[Array, Array]:
        """One target (7,) in base → position (3,) and rotation (3, 3) in the model's root."""
        T = np.asarray(T_base_target, dtype=float)
        if T.shape != (7,) or not np.isfinite(T).all():
            raise ValueError(f"expected a finite pose of shape (7,), got {T!r}")
        n = math.sqrt(float(T[3:].dot(T[3:])))
        if n < 1e-12:
            raise ValueError("target pose has a zero quaternion")
        x, y, z, w = T[3:] / n
        R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                      [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                      [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        if self._base_is_root:
            return T[:3], R
        R_wb, p_wb = self._am.R_world_base, self._am.p_world_base
        return R_wb.dot(T[:3]) + p_wb, R_wb.dot(R)

    def _seed(self, q_rad: ArrayLike) -> Array:
        q = self._to_model(q_rad)
        if q.shape != (self._n,) or not np.isfinite(q).all():
            raise ValueError(f"expected finite joints of shape ({self._n},), got {q!r}")
        return np.clip(q, self._lo, self._hi)

    def _posture_or_none(self, q_posture: ArrayLike | None) -> Array | None:
        """A posture (n,) in model order within the limits; ``None`` if absent or not finite."""
        if q_posture is None:
            return None
        q = self._to_model(q_posture)
        if q.shape != (self._n,):
            raise ValueError(f"expected a posture of shape ({self._n},), got {q.shape}")
        return np.clip(q, self._lo, self._hi) if np.isfinite(q).all() else None

    def _within(self, pe: float, re: float, pos_tol_m: float, rot_tol_rad: float) -> bool:
        """A residual within tolerance (an arm of fewer than 6 joints: the position only)."""
        return pe <= pos_tol_m and (self.underactuated or re <= rot_tol_rad)

    def _result(self, q: Array, pe: float, re: float, it: int, pos_tol_m: float,
                rot_tol_rad: float) -> IKResult:
        return IKResult(q_rad=self._from_model(q).copy(),
                        ok=self._within(pe, re, pos_tol_m, rot_tol_rad),
                        pos_err_m=pe, rot_err_rad=re, iterations=it)

    def solve(self, T_base_ee_target: ArrayLike, q_seed: ArrayLike,
              q_posture: ArrayLike | None = None, *, pos_tol_m: float = 1e-3,
              rot_tol_rad: float = 1e-2, max_iter: int = 100,
              posture_step_rad: float = math.inf) -> IKResult:
        """Joints (n,) [rad] putting the tool at ``T_base_ee_target`` (7,), warm-started at
        ``q_seed`` (n,) and pulled toward ``q_posture`` (n,) in the Jacobian's null space
        (``None`` or NaN: the least-norm change from the seed). ``posture_step_rad`` bounds the
        posture's motion of any joint over the whole solve (default: until it settles)."""
        T = np.array(T_base_ee_target, dtype=float)   # a copy: writable, one compiled variant
        seed = self._to_model(q_seed)
        posture = None if q_posture is None else self._to_model(q_posture)
        n = (self._n,)
        if T.shape == (7,) and seed.shape == n and (posture is None or posture.shape == n):
            # one compiled call: target and seed checked, posture (if finite) and seed clipped
            q, pe, re, it, valid = self._solver.solve_pose(
                T, self._am.R_world_base, self._am.p_world_base, seed, posture, max_iter,
                pos_tol_m, self._rot_tol(rot_tol_rad), posture_step_rad, False)
            if valid:
                return self._result(q, pe, self._rot_residual(re), it, pos_tol_m, rot_tol_rad)
        self._target_one(T)               # raise what is wrong with the target or the joints
        self._seed(q_seed)
        self._posture_or_none(q_posture)
        raise ValueError(f"cannot solve for the target {T!r} from {q_seed!r}")

    def solve_chained(self, targets: ArrayLike, q_seed: ArrayLike, q_posture: ArrayLike, *,
                      pos_tol_m: float = 1e-3, rot_tol_rad: float = 1e-2, max_iter: int = 100,
                      posture_step_rad: float = math.inf) -> ChainedIK:
        """:meth:`solve` of each of ``targets`` (B, 7) in turn, each warm-started at the
        previous one's solution (the first at ``q_seed`` (n,)) and pulled toward its row of
        ``q_posture`` (B, n): the answers of B calls of :meth:`solve`, without their per-call
        checks and result objects (the control loop's batched steps)."""
        T = np.asarray(targets, dtype=float)
        P = self._to_model(q_posture)
        q = self._to_model(q_seed)
        B = T.shape[0]
        if T.shape != (B, 7) or P.shape != (B, self._n) or q.shape != (self._n,):
            raise ValueError(f"expected targets (B, 7), postures (B, {self._n}) and a seed "
                             f"({self._n},), got {T.shape}, {P.shape}, {q.shape}")
        # one compiled loop over the targets (no call into the kernel per target)
        Q, pe, re, it, solved = self._solver.solve_chained(
            T, self._am.R_world_base, self._am.p_world_base, q, P, max_iter, pos_tol_m,
            self._rot_tol(rot_tol_rad), posture_step_rad, False)
        if solved < B:   # raise what is wrong with this target or seed
            seed = Q[solved - 1] if solved else q
            self.solve(T[solved], self._from_model(seed), self._from_model(P[solved]),
                       pos_tol_m=pos_tol_m, rot_tol_rad=rot_tol_rad)
            raise ValueError(f"cannot solve for the target {T[solved]!r}")
        re = re / self._rot_w
        ok = (pe <= pos_tol_m) & (self.underactuated | (re <= rot_tol_rad))
        return ChainedIK(self._from_model(Q), ok, pe, re, it)

    def neutral_rad(self) -> Array:
        """The middle of every joint's range (n,) [rad]."""
        return 0.5 * (self.lower_rad + self.upper_rad)

    def warm_up(self) -> None:
        """Compile the IK kernels (or load them from numba's cache) before the first real use:
        a solve from the middle of the joint ranges, then the compiled chain's FK (used once the
        solver is built), the calls a run makes first. The kernels do not depend on the arm:
        one compiled variant serves every robot."""
        q = self.neutral_rad()
        self.solve(self.fk(q), q)
        self.fk(q)

    def random_q(self, rng: np.random.Generator, n: int | None = None) -> Array:
        """Uniform joint configurations within the limits, (n_joints,) or (n, n_joints) [rad]."""
        size = (self._n,) if n is None else (n, self._n)
        return rng.uniform(self.lower_rad, self.upper_rad, size=size)

    def solve_cold(self, T_base_ee_target: ArrayLike, *, rng: np.random.Generator | None = None,
                   restarts: int = 40, pos_tol_m: float = 1e-3, rot_tol_rad: float = 1e-2,
                   max_iter: int = 60) -> IKResult:
        """IK without a warm start: from the middle of the joint ranges, then from up to
        ``restarts`` uniform random seeds (``rng``, default seeded 0) until one is within
        tolerance; otherwise the best residual found, with ``ok=False``. An arm of fewer than 6
        joints, once a seed holds the position, tries ``UNDERACTUATED_EXTRA_SEEDS`` more for a
        closer orientation unless it is within ``rot_tol_rad``. ``iterations`` counts the steps
        of all attempts."""
        rng = np.random.default_rng(0) if rng is None else rng
        p_des, R_des = self._target_one(T_base_ee_target)
        w = ROT_WEIGHT_M_PER_RAD
        best = (self._mid, math.inf, math.inf)
        best_key = (True, math.inf)
        total = 0
        seed = self._mid
        extra = 0
        for attempt in range(restarts + 1):
            if attempt:
                seed = self._to_model(self.random_q(rng))
            q, pe, re, it = self._newton(seed, p_des, R_des, None, max_iter, pos_tol_m,
                                         rot_tol_rad, 0.0, avoid_limits=False)
            total += it
            # positions held first, then the closest orientation (the pose residual otherwise)
            held = pe <= pos_tol_m and self.underactuated
            key = (not held, re if held else pe + w * re)
            if key < best_key:
                best, best_key = (q, pe, re), key
            if pe <= pos_tol_m and re <= rot_tol_rad:
                break
            if held:
                extra += 1
                if extra > UNDERACTUATED_EXTRA_SEEDS:
                    break
        return self._result(*best, total, pos_tol_m, rot_tol_rad)

    def _track(self, q: Array, dq_pred: Array, p_des: Array, R_des: Array,
               posture: Array | None, max_iter: int, pos_tol: float, rot_tol: float,
               posture_step: float) -> tuple[Array, float, float, int]:
        """One tracking step (model order) seeded at ``q + dq_pred``, the predicted change (the
        last change of the solution, blended with the posture's change where there is one: near
        a singularity that says which way the demonstration went)."""
        seed = q + dq_pred
        if np.maximum.reduce(np.abs(seed - self._mid) - self._half) > 0.0:
            seed = np.clip(seed, self._lo, self._hi)
        # 7 joints: the posture pull acts in the self-motion; 6 or fewer have none, and the
        # pull (as the posture's change in the predicted seed) would drag the solution toward
        # another branch: the warm start's is continued
        pull = posture if self._n > 6 else None
        out = self._newton(seed, p_des, R_des, pull, max_iter, pos_tol, rot_tol,
                           posture_step, True)
        if posture is not None and not self._within(out[1], out[2], pos_tol, rot_tol):
            # The continuation is stuck (e.g. on another wrist branch, against a limit): try
            # from the posture itself. Reaching the waypoint then costs a jump, which the result
            # shows; otherwise the closest configuration of the continuation is kept.
            retry = self._newton(posture, p_des, R_des, posture, max_iter, pos_tol, rot_tol,
                                 math.inf, True)
            if self._within(retry[1], retry[2], pos_tol, rot_tol):
                return retry
        return out

    def tracker(self, q_start: ArrayLike, *, pos_tol_m: float = 1e-3, rot_tol_rad: float = 1e-2,
                max_iter: int = 50, posture_step_rad: float = 0.02) -> PathTracker:
        """A :class:`PathTracker` starting at ``q_start`` (n,) [rad]: :meth:`solve_path` one
        waypoint at a time, for callers whose next target depends on the last solution."""
        return PathTracker(self, q_start, pos_tol_m=pos_tol_m, rot_tol_rad=rot_tol_rad,
                           max_iter=max_iter, posture_step_rad=posture_step_rad)

    def solve_path(self, targets: ArrayLike, q_start: ArrayLike,
                   q_posture: ArrayLike | None = None, *, pos_tol_m: float = 1e-3,
                   rot_tol_rad: float = 1e-2, max_iter: int = 50,
                   posture_step_rad: float = 0.02
                   ) -> tuple[Array, NDArray[np.bool_], Array, Array]:
        """Track ``targets`` (N, 7) from ``q_start`` (n,).

        Each waypoint is warm-started at the previous solution plus a predicted change (the last
        change, blended with the posture's), so the arm follows one branch and never jumps to
        another. It is pulled toward ``q_posture[i]`` (N, n) (``None``, or a row with NaN: no
        posture, least-norm motion), with joints also kept off their limits; this pull adds at
        most ``posture_step_rad`` per waypoint to the predicted motion, so an abrupt change of
        posture is followed smoothly. A waypoint that the continuation cannot reach is solved
        again from its posture (reaching it with a jump that shows in ``Q``); one that still
        fails keeps its closest configuration, and the next starts from there unpredicted.

        Returns ``Q`` (N, n) [rad], ``ok`` (N,), ``pos_err`` (N,) [m], ``rot_err`` (N,) [rad].
        """
        p_des, R_des = self._target_world(targets)
        if p_des.ndim != 2:
            raise ValueError(f"expected targets of shape (N, 7), got {np.shape(targets)}")
        n = p_des.shape[0]
        q = self._seed(q_start)
        postures: list[Array | None] = [None] * n
        if q_posture is not None:
            P = self._to_model(q_posture)
            if P.shape != (n, self._n):
                raise ValueError(f"expected q_posture of shape ({n}, {self._n}), got {P.shape}")
            P = np.clip(P, self._lo, self._hi)
            postures = [row if np.isfinite(row).all() else None for row in P]
        Q = np.empty((n, self._n))
        pos_err = np.empty(n)
        rot_err = np.empty(n)
        track = self._track
        dq_pred = np.zeros(self._n)
        for i in range(n):
            q_new, pe, re, _ = track(q, dq_pred, p_des[i], R_des[i], postures[i], max_iter,
                                     pos_tol_m, rot_tol_rad, posture_step_rad)
            if not self._within(pe, re, pos_tol_m, rot_tol_rad):
                dq_pred = np.zeros(self._n)       # a failed waypoint predicts nothing
            else:
                dq_pred = q_new - q
                p_now, p_next = postures[i], postures[i + 1] if i + 1 < n else None
                if p_now is not None and p_next is not None and self._n > 6:
                    dq_pred = _predict(dq_pred, p_next - p_now)
            q = q_new
            Q[i] = q
            pos_err[i] = pe
            rot_err[i] = re
        ok = (pos_err <= pos_tol_m) & (self.underactuated | (rot_err <= rot_tol_rad))
        return self._from_model(Q), ok, pos_err, rot_err


def _predict(dq_solution: Array, dq_posture: Array) -> Array:
    """A tracking seed's change [rad]: the last change of the solution blended with the
    posture's change since the last waypoint."""
    return (1.0 - PREDICT_POSTURE_SHARE) * dq_solution + PREDICT_POSTURE_SHARE * dq_posture


class PathTracker:
    """Incremental form of :meth:`ArmKinematics.solve_path`: :meth:`step` solves the next
    waypoint warm-started from the previous solution; :attr:`q_rad` is the current one."""

    def __init__(self, kin: ArmKinematics, q_start: ArrayLike, *, pos_tol_m: float = 1e-3,
                 rot_tol_rad: float = 1e-2, max_iter: int = 50,
                 posture_step_rad: float = 0.02) -> None:
        self._kin = kin
        self._q = kin._seed(q_start)
        self._dq_pred = np.zeros(kin.n_joints)
        self._posture: Array | None = None
        self._tol = (pos_tol_m, rot_tol_rad)
        self._max_iter = max_iter
        self._posture_step = posture_step_rad

    @property
    def q_rad(self) -> Array:
        """The last solution (n,) [rad] (``q_start`` before the first step)."""
        return self._kin._from_model(self._q).copy()

    def step(self, T_base_ee_target: ArrayLike, q_posture: ArrayLike | None = None) -> IKResult:
        """Solve the next waypoint ``T_base_ee_target`` (7,), pulled toward ``q_posture`` (n,)."""
        kin = self._kin
        p_des, R_des = kin._target_one(T_base_ee_target)
        posture = kin._posture_or_none(q_posture)
        if posture is not None and self._posture is not None and kin.n_joints > 6:
            self._dq_pred = _predict(self._dq_pred, posture - self._posture)
        q, pe, re, it = kin._track(self._q, self._dq_pred, p_des, R_des, posture,
                                   self._max_iter, *self._tol, self._posture_step)
        self._dq_pred = q - self._q if kin._within(pe, re, *self._tol) else 0.0 * q
        self._q, self._posture = q, posture
        return kin._result(q, pe, re, it, *self._tol)
