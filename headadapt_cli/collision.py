"""The robot as geometry for the person check: the moving arm's collision geometry from the URDF
(pinocchio's ``GeometryModel``, ``COLLISION``), plus the object the tool holds for a task.

The URDF, the arm's joints and the tool frame come from the run's ArmKinematics, so any arm
works: the model is reduced to the arm's joints (the others locked at their neutral value, as
for IK) and the geometry objects that move with them are kept — the robot's fixed parts and the
idle arm do not move during a run and are not checked. Each part has

- its placement in ``base`` per sample (:meth:`ArmGeometry.placements`, from every joint's
  frame: the compiled forward kinematics of :func:`headadapt_cli.chain.fk_frames` over the whole
  trajectory for a serial arm, pinocchio sample by sample otherwise);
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

import numba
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


def _measured_shape(geometry: Any) -> Any:
    """What distances are measured to: a primitive as it is, a mesh as its convex hull (qhull).
    GJK on the hull costs microseconds where the mesh's triangles cost milliseconds per pair
    (JACO's links: 0.7–22 ms against 4–26 µs), and the hull holds the mesh, so a distance to it
    is never larger than the mesh's own: the conservative side, closer by up to a few
    centimetres on a concave link. (coal's convex representation of the mesh itself is not:
    its support search on a non-convex mesh can report a distance larger than the mesh's.)"""
    import coal

    if isinstance(geometry, coal.BVHModelBase):
        geometry.buildConvexHull(False, "Qt")
        return geometry.convex
    return geometry


def held_shape(obj: HeldObject) -> Any:
    """The coal geometry of a held object (its frame centred on it, z along the tool's z)."""
    import coal

    if obj.shape == "box":
        return coal.Box(*(2.0 * np.asarray(obj.size_m)))
    return coal.Cylinder(obj.size_m[0], 2.0 * obj.size_m[1])


@numba.njit(cache=True)
def _compose(frames: np.ndarray, joint: int, M_joint_x: np.ndarray,
             out: np.ndarray) -> np.ndarray:
    """``out`` (M, 4, 4) ← ``M_base_x`` from joint ``joint``'s frames (M, J, 3, 4) and the
    placement ``M_joint_x`` (4, 4) on it."""
    for m in range(frames.shape[0]):
        f = frames[m, joint]
        for i in range(3):
            for j in range(4):
                out[m, i, j] = (f[i, 0] * M_joint_x[0, j] + f[i, 1] * M_joint_x[1, j]
                                + f[i, 2] * M_joint_x[2, j])
            out[m, i, 3] += f[i, 3]
        out[m, 3, :3] = 0.0
        out[m, 3, 3] = 1.0
    return out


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
                               a, b, r, _measured_shape(obj.geometry)))
    if not parts:
        raise InputError("the arm has no collision geometry (no <collision> on its links)",
                         path=path)
    return model, parts


@functools.lru_cache(maxsize=8)
def _built(path: str, mtime_ns: int, joint_names: tuple[str, ...], tool_frame: str,
           held: tuple[HeldObject, ...], task_point_ee_m: tuple[float, ...]) -> ArmGeometry:
    """The parts and bounds of an arm (its URDF as it is on disk, joints, tool frame, held
    object and task point), derived once and copied into each :class:`ArmGeometry`."""
    geometry = object.__new__(ArmGeometry)
    geometry._build(path, mtime_ns, joint_names, tool_frame, held, task_point_ee_m)
    return geometry


class ArmGeometry:
    """The moving arm of ``kin`` (an ArmKinematics) as collision parts, plus ``held`` (the pieces
    of the task's held object) placed from ``task_point_ee_m`` in the tool frame; placements in
    ``base``."""

    parts: list[RobotPart]
    names: tuple[str, ...]

    def __init__(self, kin: Any, held: tuple[HeldObject, ...] = (),
                 task_point_ee_m: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        path = pathlib.Path(kin.urdf_path).resolve()
        shared = _built(str(path), path.stat().st_mtime_ns, tuple(kin.joint_names),
                        kin.tool_frame, tuple(held), tuple(float(x) for x in task_point_ee_m))
        self.__dict__.update(shared.__dict__)
        self.parts = list(shared.parts)
        self._data = self.model.createData()      # each its own (pinocchio's FK writes it)
        log.info("person check: %d robot part(s) of the %s arm (%s)", len(self.parts), kin.arm,
                 ", ".join(dict.fromkeys(shared.names)))

    def _build(self, path: str, mtime_ns: int, joint_names: tuple[str, ...], tool_frame: str,
               held: tuple[HeldObject, ...], task_point_ee_m: tuple[float, ...]) -> None:
        import pinocchio as pin

        model, parts = _load(path, mtime_ns, joint_names, tool_frame)
        self._pin = pin
        self.model = model
        tool = model.frames[model.getFrameId(tool_frame)]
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
        # the serial chain to the tool (None: pinocchio); the model velocity index of each arm
        # joint, in kin.joint_names order
        self._names = tuple(joint_names)
        self.v_index = np.array([model.idx_vs[model.getJointId(n)] for n in joint_names])
        self.chain = self._serial_chain(model.getFrameId(tool_frame))
        self._A = np.array([p.a_m for p in self.parts])
        self._B = np.array([p.b_m for p in self.parts])
        self.radius_m = np.array([p.radius_m for p in self.parts])
        self.lever_m = self._levers(joint_names)
        # one bounding sphere per joint for the parts moving with it (the coarsest bound)
        joints = sorted({p.joint for p in self.parts})
        self.part_group = np.array([joints.index(p.joint) for p in self.parts])
        centres = np.array([(p.M_joint_part @ np.append(0.5 * (p.a_m + p.b_m), 1.0))[:3]
                            for p in self.parts])
        r_part = self.radius_m + 0.5 * np.linalg.norm(self._B - self._A, axis=1)
        self.group_centre_m = np.zeros((len(joints), 3))
        self.group_radius_m = np.zeros(len(joints))
        for k in range(len(joints)):
            mine = self.part_group == k
            c = 0.5 * (centres[mine].min(axis=0) + centres[mine].max(axis=0))
            self.group_centre_m[k] = c
            self.group_radius_m[k] = float(np.max(np.linalg.norm(centres[mine] - c, axis=1)
                                                  + r_part[mine]))
        # the same bounds as plain arrays in the joints' frames, for the compiled broad phase:
        # per part its joint, its capsule's end points (G, 2, 3); per sphere its joint
        self.part_joint = np.array([p.joint for p in self.parts], dtype=np.int64)
        self.part_ends_m = np.array([[(p.M_joint_part @ np.append(e, 1.0))[:3]
                                      for e in (p.a_m, p.b_m)] for p in self.parts])
        self.group_joint = np.array(joints, dtype=np.int64)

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
        offset = [float(np.linalg.norm(model.jointPlacements[i].translation))
                  for i in range(model.njoints)]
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
                offsets = sum(offset[i] for i in chain[:-1])
                lever = max(lever, offsets + extent.get(k, 0.0))
            levers.append(lever)
        return np.array(levers)

    def _serial_chain(self, tool_frame: int) -> Any:
        """The compiled chain (:class:`headadapt_cli.chain.Chain`) from the model's root to the
        tool, when its joints are the model's joints in order (a serial arm) and each one the
        chain can move; else None (pinocchio sample by sample)."""
        from headadapt_cli.chain import chain_from_model

        path = []
        j = int(self.model.frames[tool_frame].parentJoint)
        while j > 0:
            path.append(j)
            j = int(self.model.parents[j])
        if path[::-1] != list(range(1, self.model.njoints)):
            return None
        try:
            return chain_from_model(self.model, tool_frame)
        except ValueError:
            return None

    def _q_v(self, Q_rad: np.ndarray) -> np.ndarray:
        """The model's joint vectors (M, nv) (angles) of the arm's joints ``Q_rad`` (M, n)."""
        Q = np.atleast_2d(np.asarray(Q_rad, dtype=float))
        Q_v = np.zeros((len(Q), self.model.nv))
        Q_v[:, self.v_index] = Q
        return Q_v

    def joint_frames(self, Q_rad: np.ndarray) -> np.ndarray:
        """``[R | p]`` (M, J, 3, 4) of every model joint ``j`` (``0``: the model's root) in
        ``base``, at joints ``Q_rad`` (M, n)."""
        Q = np.atleast_2d(np.asarray(Q_rad, dtype=float))
        n = len(Q)
        out = np.empty((n, self.model.njoints, 3, 4))
        out[:, 0] = self.M_base_world[:3]
        if self.chain is not None:
            from headadapt_cli.chain import fk_frames

            c = self.chain
            out[:, 1:] = fk_frames(c.placement, c.axis, c.prismatic, c.column,
                                   np.ascontiguousarray(self.M_base_world[:3]), self._q_v(Q))
            return out
        pin, data = self._pin, self._data
        q_model = np.tile(pin.neutral(self.model), (n, 1))
        for i in range(n):
            for name, q in zip(self._names, Q[i]):
                j = self.model.getJointId(name)
                iq = self.model.idx_qs[j]
                if self.model.nqs[j] == 2:
                    q_model[i, iq:iq + 2] = np.cos(q), np.sin(q)
                else:
                    q_model[i, iq] = q
            pin.forwardKinematics(self.model, data, q_model[i])
            for j in range(1, self.model.njoints):
                out[i, j] = (self.M_base_world @ data.oMi[j].homogeneous)[:3]
        return out

    def placements(self, Q_rad: np.ndarray,
                   frames: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Every part's placement in ``base`` at joints ``Q_rad`` (M, n) (or at the joint
        ``frames`` of :meth:`joint_frames`): rotations (M, G, 3, 3) and positions (M, G, 3),
        in :attr:`parts` order."""
        frames = self.joint_frames(Q_rad) if frames is None else frames
        M_joint_part = np.array([p.M_joint_part for p in self.parts])
        M = frames[:, self.part_joint] @ M_joint_part                 # (M, G, 3, 4)
        return M[:, :, :, :3], M[:, :, :, 3]

    def part_placement(self, frames: np.ndarray, m: int, g: int) -> np.ndarray:
        """``M_base_part`` (4, 4) of part ``g`` at sample ``m`` of the joint ``frames``."""
        part = self.parts[g]
        return np.vstack([frames[m, part.joint], [0.0, 0.0, 0.0, 1.0]]) @ part.M_joint_part

    def tool_placement(self, Q_rad: np.ndarray,
                       frames: np.ndarray | None = None) -> np.ndarray:
        """``M_base_tool`` (M, 4, 4) at joints ``Q_rad`` (M, n) (or at the joint ``frames``)."""
        if frames is None and self.chain is not None:
            from headadapt_cli.chain import fk

            c = self.chain
            R, p = fk(c.placement, c.axis, c.prismatic, c.column, c.tool, self._q_v(Q_rad))
            out = np.zeros((len(R), 4, 4))
            out[:, :3, :3] = R
            out[:, :3, 3] = p
            out[:, 3, 3] = 1.0
            # C-ordered, as joint_frames' (one compiled variant of _compose)
            frames = np.ascontiguousarray(out[:, None, :3])
            return _compose(frames, 0, self.M_base_world, np.empty_like(out))
        frames = self.joint_frames(Q_rad) if frames is None else frames
        return _compose(frames, self.tool_joint, self.M_joint_tool,
                        np.empty((len(frames), 4, 4)))

