"""The robot as geometry for the person check: the moving arm's collision geometry from the URDF
(pinocchio's ``GeometryModel``, ``COLLISION``), plus the object the tool holds for a task.

The URDF, the arm's joints and the tool frame come from the run's ArmKinematics, so any arm
works: the model is reduced to the arm's joints (the others locked at their neutral value, as
for IK) and the geometry objects that move with them are kept — the robot's fixed parts and the
idle arm do not move during a run and are not checked. Each part has

- its placement in ``base`` per sample (:meth:`ArmGeometry.placements`, vectorised forward
  kinematics over the whole trajectory for revolute chains, pinocchio sample by sample
  otherwise);
- a bounding capsule (segment + radius in the part's frame) for a cheap lower bound of its
  distance to the person;
- its exact shape as a coal (hpp-fcl) geometry for the distances of the parts within reach.

Held objects (:data:`HELD_OBJECTS`) are placed from the task's tool task point: the book's
centre, the bottle's mouth (its body behind it along the tool's z), the hand camera.
Units: metres.
"""

from __future__ import annotations

import functools
import logging
import pathlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from headadapt_cli.errors import InputError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class HeldObject:
    """What the tool holds for a task, in the tool (``ee``) frame: a ``box`` of half extents
    ``size_m`` centred at ``offset_m`` from the task point, or a ``cylinder`` (radius, half
    length, -) along the tool's z."""

    name: str
    shape: str
    size_m: tuple[float, float, float]
    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)


#: task -> the object its tool holds (one or more pieces), relative to the task's tool task
#: point: a 22 x 16 x 3 cm book centred on it; a 0.5 l bottle, its 1.5 cm neck ending there and
#: its 3.5 cm body 4 cm behind; the hand camera around it
HELD_OBJECTS: dict[str, tuple[HeldObject, ...]] = {
    "book": (HeldObject("book", "box", (0.11, 0.08, 0.015)),),
    "bottle": (HeldObject("bottle neck", "cylinder", (0.015, 0.02, 0.0), (0.0, 0.0, -0.02)),
               HeldObject("bottle", "cylinder", (0.035, 0.085, 0.0), (0.0, 0.0, -0.125))),
    "video": (HeldObject("hand camera", "box", (0.025, 0.025, 0.02)),),
}


@dataclass(frozen=True)
class RobotPart:
    """One collision object: ``name`` (its link), ``joint`` (the model joint it moves with),
    ``M_joint_part`` (4, 4) its placement in that joint's frame, the bounding capsule ``a_m``,
    ``b_m`` (3,) and ``radius_m`` in its own frame, its coal geometry ``shape`` and whether it
    is the held object."""

    name: str
    joint: int
    M_joint_part: np.ndarray
    a_m: np.ndarray
    b_m: np.ndarray
    radius_m: float
    shape: Any
    held: bool = False


def _bound(geometry: Any) -> tuple[np.ndarray, np.ndarray, float]:
    """A capsule (end points, radius) holding ``geometry`` in its own frame."""
    import coal

    if isinstance(geometry, coal.Sphere):
        z = np.zeros(3)
        return z, z, float(geometry.radius)
    if isinstance(geometry, (coal.Cylinder, coal.Capsule)):
        h = float(geometry.halfLength)
        return np.array([0, 0, -h]), np.array([0, 0, h]), float(geometry.radius)
    geometry.computeLocalAABB()
    lo = np.array(geometry.aabb_local.min_)
    hi = np.array(geometry.aabb_local.max_)
    c, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    axis = int(np.argmax(half))
    d = np.zeros(3)
    d[axis] = half[axis]
    return c - d, c + d, float(np.linalg.norm(np.delete(half, axis)))


def held_shape(obj: HeldObject) -> Any:
    """The coal geometry of a held object (its frame centred on it, z along the tool's z)."""
    import coal

    if obj.shape == "box":
        return coal.Box(*(2.0 * np.asarray(obj.size_m)))
    return coal.Cylinder(obj.size_m[0], 2.0 * obj.size_m[1])


def _times(M: np.ndarray, C: np.ndarray) -> np.ndarray:
    """``M @ C`` for a stack ``M`` (n, 4, 4) and one ``C`` (4, 4), as one flat product."""
    return (np.ascontiguousarray(M).reshape(-1, 4) @ C).reshape(M.shape)


def _homogeneous(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = p
    return M


@functools.lru_cache(maxsize=8)
def _load(path: str, mtime_ns: int, joints: tuple[str, ...], tool: str) -> tuple[Any, list]:
    """The reduced model and the moving arm's collision parts (cached per file and arm)."""
    import pinocchio as pin

    full = pin.buildModelFromUrdf(path)
    # the meshes of package:// URIs: try the folders above the URDF (…/share/<package>/…)
    dirs = [str(p) for p in pathlib.Path(path).parents][:6]
    try:
        geom = pin.buildGeomFromUrdf(full, path, pin.GeometryType.COLLISION, package_dirs=dirs)
    except (ValueError, RuntimeError) as err:
        raise InputError(f"cannot load the collision geometry ({err})", path=path) from err
    keep = set(joints)
    lock = [full.getJointId(n) for n in full.names[1:] if n not in keep]
    model, geom = pin.buildReducedModel(full, geom, lock, pin.neutral(full))
    parts = []
    for obj in geom.geometryObjects:
        if obj.parentJoint == 0:
            continue   # fixed to the base: does not move during a run
        a, b, r = _bound(obj.geometry)
        M = obj.placement
        parts.append(RobotPart(model.frames[obj.parentFrame].name, int(obj.parentJoint),
                               _homogeneous(np.array(M.rotation), np.array(M.translation)),
                               a, b, r, obj.geometry))
    if not parts:
        raise InputError("the arm has no collision geometry (no <collision> on its links)",
                         path=path)
    return model, parts


class ArmGeometry:
    """The moving arm of ``kin`` (an ArmKinematics) as collision parts, plus ``held`` (the pieces
    of the task's held object) placed from ``task_point_ee_m`` in the tool frame; placements in
    ``base``."""

    def __init__(self, kin: Any, held: tuple[HeldObject, ...] = (),
                 task_point_ee_m: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        import pinocchio as pin

        path = pathlib.Path(kin.urdf_path).resolve()
        model, parts = _load(str(path), path.stat().st_mtime_ns, tuple(kin.joint_names),
                             kin.tool_frame)
        self._pin = pin
        self.model = model
        self._data = model.createData()
        tool = model.frames[model.getFrameId(kin.tool_frame)]
        self.tool_joint = int(tool.parentJoint)
        self.M_joint_tool = _homogeneous(np.array(tool.placement.rotation),
                                         np.array(tool.placement.translation))
        base = model.frames[model.getFrameId("base")] if model.existFrame("base") else None
        M_world_base = (np.eye(4) if base is None else
                        _homogeneous(np.array(base.placement.rotation),
                                     np.array(base.placement.translation)))
        self.M_base_world = np.linalg.inv(M_world_base)
        self.parts = list(parts)
        for piece in held:
            shape = held_shape(piece)
            a, b, r = _bound(shape)
            M_tool_obj = _homogeneous(np.eye(3), np.asarray(task_point_ee_m)
                                      + np.asarray(piece.offset_m))
            self.parts.append(RobotPart(piece.name, self.tool_joint,
                                        self.M_joint_tool @ M_tool_obj, a, b, r, shape,
                                        held=True))
        self.names = tuple(p.name for p in self.parts)
        # model q index per arm joint, in kin.joint_names order
        self._q_index = np.array([model.idx_qs[model.getJointId(n)] for n in kin.joint_names])
        self._chain = self._revolute_chain()
        self._A = np.array([p.a_m for p in self.parts])
        self._B = np.array([p.b_m for p in self.parts])
        self.radius_m = np.array([p.radius_m for p in self.parts])
        self.lever_m = self._levers(kin.joint_names)
        self._ends: list[tuple[int, np.ndarray, np.ndarray]] | None = None
        # one bounding sphere per joint for the parts moving with it (the coarsest bound)
        joints = sorted({p.joint for p in self.parts})
        self.part_group = np.array([joints.index(p.joint) for p in self.parts])
        self._group_joints = joints
        centres = np.array([(p.M_joint_part @ np.append(0.5 * (p.a_m + p.b_m), 1.0))[:3]
                            for p in self.parts])
        r_part = self.radius_m + 0.5 * np.linalg.norm(self._B - self._A, axis=1)
        self._group_centre = np.zeros((len(joints), 3))
        self.group_radius_m = np.zeros(len(joints))
        for k in range(len(joints)):
            mine = self.part_group == k
            c = 0.5 * (centres[mine].min(axis=0) + centres[mine].max(axis=0))
            self._group_centre[k] = c
            self.group_radius_m[k] = float(np.max(np.linalg.norm(centres[mine] - c, axis=1)
                                                  + r_part[mine]))
        log.info("person check: %d robot part(s) of the %s arm (%s)", len(self.parts), kin.arm,
                 ", ".join(dict.fromkeys(self.names)))

    def _levers(self, joint_names: tuple[str, ...]) -> np.ndarray:
        """Per arm joint (``kin.joint_names`` order), a bound [m] on how far any point of a part
        moving with it lies from its axis: turning the joint by Δq moves no point farther than
        ``lever · |Δq|``. The sum of the joint offsets down the chain plus the parts' extents."""
        model = self.model
        extent: dict[int, float] = {}
        for part in self.parts:
            reach = (float(np.linalg.norm(part.M_joint_part[:3, 3])) + part.radius_m
                     + 0.5 * float(np.linalg.norm(part.b_m - part.a_m))
                     + float(max(np.linalg.norm(part.a_m), np.linalg.norm(part.b_m))))
            extent[part.joint] = max(extent.get(part.joint, 0.0), reach)
        levers = []
        for name in joint_names:
            j = model.getJointId(name)
            lever = 0.0
            for k in range(j, model.njoints):
                chain = [k]
                while chain[-1] > j:
                    chain.append(int(model.parents[chain[-1]]))
                if chain[-1] != j:
                    continue      # not downstream of j
                offsets = sum(float(np.linalg.norm(model.jointPlacements[i].translation))
                              for i in chain[:-1])
                lever = max(lever, offsets + extent.get(k, 0.0))
            levers.append(lever)
        return np.array(levers)

    def _revolute_chain(self) -> list[tuple[int, np.ndarray, np.ndarray, int]] | None:
        """Per joint: (parent, placement in the parent, axis, q index), when every joint is a
        revolute joint of one degree of freedom; otherwise None (pinocchio per sample)."""
        chain = []
        for j in range(1, self.model.njoints):
            joint = self.model.joints[j]
            kind = joint.shortname()
            if kind in ("JointModelRX", "JointModelRY", "JointModelRZ"):
                axis = np.eye(3)["XYZ".index(kind[-1])]
            elif kind == "JointModelRevoluteUnaligned":
                axis = np.array(joint.extract().axis, dtype=float)
            else:
                return None
            M = self.model.jointPlacements[j]
            chain.append((int(self.model.parents[j]),
                          _homogeneous(np.array(M.rotation), np.array(M.translation)), axis,
                          int(self.model.idx_qs[j])))
        return chain

    def joint_frames(self, Q_rad: np.ndarray) -> list[np.ndarray]:
        """``M_base_joint`` (M, 4, 4) of every model joint at joints ``Q_rad`` (M, 7)."""
        Q = np.atleast_2d(np.asarray(Q_rad, dtype=float))
        q_model = np.zeros((len(Q), self.model.nq))
        q_model[:, self._q_index] = Q
        n = len(Q)
        frames = [np.broadcast_to(self.M_base_world, (n, 4, 4))]
        if self._chain is None:
            pin, data = self._pin, self._data
            out = np.empty((self.model.njoints - 1, n, 4, 4))
            for i in range(n):
                pin.forwardKinematics(self.model, data, q_model[i])
                for j in range(1, self.model.njoints):
                    out[j - 1, i] = self.M_base_world @ data.oMi[j].homogeneous
            return frames + list(out)
        for parent, M_parent_joint, axis, iq in self._chain:
            c, s = np.cos(q_model[:, iq]), np.sin(q_model[:, iq])
            K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]],
                          [-axis[1], axis[0], 0]])
            # Rodrigues: R = I + s K + (1 − c) K², one row of 9 per sample
            R = (np.eye(3).ravel() + s[:, None] * K.ravel()
                 + (1 - c)[:, None] * (K @ K).ravel()).reshape(n, 3, 3)
            M = _times(frames[parent], M_parent_joint)
            out = M.copy()
            out[:, :3, :3] = M[:, :3, :3] @ R
            frames.append(out)
        return frames

    def placements(self, Q_rad: np.ndarray,
                   frames: list[np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Every part's placement in ``base`` at joints ``Q_rad`` (M, 7) (or at the joint
        ``frames`` of :meth:`joint_frames`): rotations (M, G, 3, 3) and positions (M, G, 3),
        in :attr:`parts` order."""
        frames = self.joint_frames(Q_rad) if frames is None else frames
        M = np.stack([_times(frames[p.joint], p.M_joint_part) for p in self.parts], axis=1)
        return M[:, :, :3, :3], M[:, :, :3, 3]

    def bound_ends(self, frames: list[np.ndarray], rows: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
        """The bounding capsules' end points in ``base`` (S, G, 3) at the samples ``rows`` of
        the joint ``frames``: one product per joint for all its parts."""
        if self._ends is None:
            self._ends = []
            for j in sorted({p.joint for p in self.parts}):
                members = [g for g, p in enumerate(self.parts) if p.joint == j]
                E = np.array([[*(self.parts[g].M_joint_part @ np.append(e, 1.0))[:3], 1.0]
                              for g in members for e in (self.parts[g].a_m, self.parts[g].b_m)])
                self._ends.append((j, np.array(members), E.T))
        a = np.empty((len(rows), len(self.parts), 3))
        b = np.empty_like(a)
        for j, mine, E in self._ends:
            X = (frames[j][rows] @ E)[:, :3]             # (S, 3, 2k)
            a[:, mine] = X[:, :, 0::2].transpose(0, 2, 1)
            b[:, mine] = X[:, :, 1::2].transpose(0, 2, 1)
        return a, b

    def part_placement(self, frames: list[np.ndarray], m: int, g: int) -> np.ndarray:
        """``M_base_part`` (4, 4) of part ``g`` at sample ``m`` of the joint ``frames``."""
        part = self.parts[g]
        return frames[part.joint][m] @ part.M_joint_part

    def group_centres(self, frames: list[np.ndarray]) -> np.ndarray:
        """The per-joint bounding spheres' centres (M, J, 3) at the joint ``frames``; radii
        :attr:`group_radius_m`, the part -> sphere map :attr:`part_group`."""
        return np.stack([frames[j][:, :3, :3] @ c + frames[j][:, :3, 3]
                         for j, c in zip(self._group_joints, self._group_centre)], axis=1)

    def tool_placement(self, Q_rad: np.ndarray,
                       frames: list[np.ndarray] | None = None) -> np.ndarray:
        """``M_base_tool`` (M, 4, 4) at joints ``Q_rad`` (M, 7) (or at the joint ``frames``)."""
        frames = self.joint_frames(Q_rad) if frames is None else frames
        return _times(frames[self.tool_joint], self.M_joint_tool)

    def bound_segments(self, R: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The bounding capsules' end points in ``base`` (M, G, 3) for placements ``R``, ``p``."""
        a = (R @ self._A[None, :, :, None])[..., 0] + p
        b = (R @ self._B[None, :, :, None])[..., 0] + p
        return a, b
