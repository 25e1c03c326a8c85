"""A parametric person (head, neck, shoulders) sitting in a chair before a wall.

Everything is a union of analytic primitives that ray-cast in closed form: ellipsoids, capsules,
boxes and planes (:mod:`headadapt_cli.sim.render` casts them).

Frames (METHOD.md convention, REP-103 body axes):

- ``head``: origin at the head centre, defined as the centre of the cranium ellipsoid; x forward
  out of the face (nose direction), y to the person's left, z up.
- ``torso``: origin at the base of the neck, between the shoulders; x forward, y left, z up.
  The neck, shoulders, chest and upper arms follow it; the head turns on the neck about a pivot
  (:meth:`SubjectShape.T_torso_head`), and the neck capsule joins torso and head whatever the
  head pose.
- ``chair``: origin at the centre of the backrest box; x forward (towards the seat), z up.
- ``occ``: an occluder's own frame (for the hand: palm centre, x out of the palm, z along the
  fingers).

Per-pixel labels: :data:`LABEL_NONE` (no surface), :data:`LABEL_HEAD` (cranium, face, ears,
hair), :data:`LABEL_BODY` (neck, shoulders, chest, arms), :data:`LABEL_SCENE` (chair, wall),
:data:`LABEL_OCCLUDER` (hand or object).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from functools import lru_cache
from types import MappingProxyType

import numpy as np
from numpy.typing import ArrayLike, NDArray

from headadapt_cli.geometry import matrix_to_quat, pose_inv, pose_mul, quat_to_matrix

Vec = NDArray[np.float64]

LABEL_NONE, LABEL_HEAD, LABEL_BODY, LABEL_SCENE, LABEL_OCCLUDER = 0, 1, 2, 3, 4
LABEL_NAMES = ("none", "head", "body", "scene", "occluder")
HAIR_STYLES = ("none", "short", "long")


# --- rotations ---------------------------------------------------------------------------------

def rot_x(a: float) -> Vec:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> Vec:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> Vec:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def ypr_matrix(yaw_rad: float, pitch_rad: float, roll_rad: float) -> Vec:
    """``Rz(yaw)·Ry(pitch)·Rx(roll)``: yaw > 0 turns to the left, pitch > 0 looks down
    (right-hand rule about the left-pointing y axis), roll > 0 tilts towards the right shoulder."""
    return rot_z(yaw_rad) @ rot_y(pitch_rad) @ rot_x(roll_rad)


def make_pose(R: ArrayLike, t: ArrayLike) -> Vec:
    """(7,) pose from a rotation matrix and a translation [m]."""
    return np.concatenate([np.asarray(t, dtype=float), matrix_to_quat(np.asarray(R, dtype=float))])


def _float3(values: Iterable[float]) -> tuple[float, float, float]:
    """Exactly three values as floats (a 3-vector field of a value)."""
    a, b, c = (float(v) for v in values)
    return a, b, c


def _bgr3(values: Iterable[int]) -> tuple[int, int, int]:
    """Exactly three values as ints (a bgr8 colour)."""
    b, g, r = (int(v) for v in values)
    return b, g, r


def _rt(T: ArrayLike) -> tuple[Vec, Vec]:
    T = np.asarray(T, dtype=float)
    return quat_to_matrix(T[3:]), T[:3]


# --- primitives ----------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Surface:
    """What a primitive looks like: per-pixel ``label``, colour ``bgr`` (0…255) and the probability
    ``dropout`` that a Kinect return from it is lost (dark hair)."""

    label: int
    bgr: tuple[int, int, int]
    dropout: float = 0.0


@dataclass(frozen=True, eq=False)
class Ellipsoid:
    """Ellipsoid: centre [m], semi-axes [m] along the columns of ``R``.

    ``keep`` = (n (3,), o [m]) makes the solid ``ellipsoid ∩ {p : n·p ≤ o}`` (a hair cap cut at the
    hairline; the cut face is visible where nothing lies in front of it).
    """

    centre_m: Vec
    axes_m: Vec
    R: Vec
    surface: Surface
    keep: tuple[Vec, float] | None = None

    def moved(self, R: Vec, t: Vec) -> Ellipsoid:
        return Ellipsoid(R @ self.centre_m + t, self.axes_m, R @ self.R, self.surface,
                         _move_halfspace(self.keep, R, t))


@dataclass(frozen=True, eq=False)
class Capsule:
    """Capsule: the points within ``radius_m`` of the segment ``p0_m``–``p1_m``."""

    p0_m: Vec
    p1_m: Vec
    radius_m: float
    surface: Surface

    def moved(self, R: Vec, t: Vec) -> Capsule:
        return Capsule(R @ self.p0_m + t, R @ self.p1_m + t, self.radius_m, self.surface)


@dataclass(frozen=True, eq=False)
class Box:
    """Box: centre [m], half sizes [m] along the columns of ``R``."""

    centre_m: Vec
    half_m: Vec
    R: Vec
    surface: Surface

    def moved(self, R: Vec, t: Vec) -> Box:
        return Box(R @ self.centre_m + t, self.half_m, R @ self.R, self.surface)


@dataclass(frozen=True, eq=False)
class Plane:
    """Plane ``normal·p = offset_m``; seen from the side that ``normal`` points away from."""

    normal: Vec
    offset_m: float
    surface: Surface

    def moved(self, R: Vec, t: Vec) -> Plane:
        n = R @ self.normal
        return Plane(n, float(self.offset_m + n @ t), self.surface)


Primitive = Ellipsoid | Capsule | Box | Plane


def _move_halfspace(hs: tuple[Vec, float] | None, R: Vec, t: Vec) -> tuple[Vec, float] | None:
    if hs is None:
        return None
    n = R @ hs[0]
    return n, float(hs[1] + n @ t)


def _ell(c, axes, surface, R=None, keep=None) -> Ellipsoid:
    return Ellipsoid(np.asarray(c, float), np.asarray(axes, float),
                     np.eye(3) if R is None else np.asarray(R, float), surface, keep)


def support_point(e: Ellipsoid, direction: ArrayLike) -> Vec:
    """The surface point of ``e`` farthest along ``direction`` (its frame)."""
    d = np.asarray(direction, float)
    A = e.R @ np.diag(e.axes_m ** 2) @ e.R.T
    return e.centre_m + A @ d / np.sqrt(d @ A @ d)


def _front_x(c: Vec, axes: Vec, y: float, z: float) -> float:
    """Front-most x of an axis-aligned ellipsoid at (y, z) (−inf outside its shadow)."""
    r = 1.0 - ((y - c[1]) / axes[1]) ** 2 - ((z - c[2]) / axes[2]) ** 2
    return float(c[0] + axes[0] * np.sqrt(r)) if r > 0 else -np.inf


# --- subject -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class SubjectShape:
    """Shape parameters of one person [m, rad]; the defaults are an average adult.

    ``head_scale`` scales every head-frame length; ``face_width``/``face_length`` scale the face
    sideways/vertically; protrusions are measured forward from the face beneath. Hair styles:
    ``none`` (bald), ``short`` (a shell over the cranium behind the hairline) and ``long`` (plus a
    mass down the back of the neck); ``hair_dropout`` is the probability that a Kinect return on
    the hair is lost (dark hair absorbs the projector's infrared). Colours are ``bgr`` 0…255.
    """

    name: str = "average"
    head_scale: float = 1.0
    cranium_axes_m: tuple[float, float, float] = (0.095, 0.076, 0.093)
    face_width: float = 1.0
    face_length: float = 1.0
    brow_m: float = 0.008
    nose_protrusion_m: float = 0.022
    nose_width_m: float = 0.014
    nose_height_m: float = 0.030
    nose_tilt_rad: float = -0.45
    cheek_m: float = 0.008
    lips_m: float = 0.009
    chin_m: float = 0.022
    ear_scale: float = 1.0
    ear_flare_rad: float = 0.35
    eye_half_sep_m: float = 0.032
    hair_style: str = "short"
    hair_thickness_m: float = 0.012
    hairline_m: float = 0.006
    hair_dropout: float = 0.0
    skin_bgr: tuple[int, int, int] = (150, 180, 220)
    hair_bgr: tuple[int, int, int] = (40, 50, 70)
    shirt_bgr: tuple[int, int, int] = (150, 90, 40)
    neck_radius_m: float = 0.058
    neck_length_m: float = 0.10
    shoulder_half_width_m: float = 0.21
    torso_half_width_m: float = 0.165
    torso_half_depth_m: float = 0.11

    def __post_init__(self) -> None:
        if self.hair_style not in HAIR_STYLES:
            raise ValueError(f"hair_style must be one of {HAIR_STYLES}, not {self.hair_style!r}")
        if not 0.0 <= self.hair_dropout <= 1.0:
            raise ValueError(f"hair_dropout must be in [0, 1], not {self.hair_dropout}")

    # landmarks in the head frame -------------------------------------------------------------
    @property
    def _eye_z(self) -> float:
        return -0.004 * self.head_scale

    def _face_surface_x(self, y: float, z: float) -> float:
        """Front of cranium ∪ face at (y, z) of the head frame [m]."""
        c, face = _head_core(self)
        return max(_front_x(c.centre_m, c.axes_m, y, z), _front_x(face.centre_m, face.axes_m, y, z))

    def eye_head_m(self, side: str) -> Vec:
        """(3,) the surface point of the ``left`` or ``right`` eye in the head frame [m]."""
        y = self.eye_half_sep_m * self.head_scale * (1.0 if side == "left" else -1.0)
        return np.array([self._face_surface_x(y, self._eye_z), y, self._eye_z])

    @property
    def eyes_centre_head_m(self) -> Vec:
        """(3,) midpoint of the two eyes' surface points in the head frame [m]."""
        return 0.5 * (self.eye_head_m("left") + self.eye_head_m("right"))

    @property
    def mouth_head_m(self) -> Vec:
        """(3,) front of the lips (mouth centre) in the head frame [m]."""
        return support_point(head_parts(self)["lips"], (1.0, 0.0, 0.0))

    @property
    def nose_tip_head_m(self) -> Vec:
        """(3,) the nose tip (front-most point of the nose) in the head frame [m]."""
        return support_point(head_parts(self)["nose"], (1.0, 0.0, 0.0))

    @property
    def face_centre_head_m(self) -> Vec:
        """(3,) face centre: midway between the eyes' centre and the mouth, in the head frame."""
        return 0.5 * (self.eyes_centre_head_m + self.mouth_head_m)

    # kinematics -------------------------------------------------------------------------------
    @property
    def neck_pivot_torso_m(self) -> Vec:
        """(3,) the point of the torso frame about which the head turns [m]."""
        return np.array([0.0, 0.0, self.neck_length_m])

    @property
    def neck_pivot_head_m(self) -> Vec:
        """(3,) the same pivot in the head frame [m] (below and behind the head centre)."""
        return np.array([-0.012, 0.0, -0.07]) * self.head_scale

    def T_torso_head(self, yaw_rad: float = 0.0, pitch_rad: float = 0.0,
                     roll_rad: float = 0.0) -> Vec:
        """(7,) head pose on the neck for angles of :func:`ypr_matrix` relative to the torso."""
        R = ypr_matrix(yaw_rad, pitch_rad, roll_rad)
        return make_pose(R, self.neck_pivot_torso_m - R @ self.neck_pivot_head_m)

    def head_primitives(self) -> list[Primitive]:
        """The head's primitives in the head frame."""
        return list(head_parts(self).values())

    def body_primitives(self) -> list[Primitive]:
        """Chest, upper back, shoulders and upper arms in the torso frame."""
        return list(_body_parts(self))

    def neck_primitive(self, T_torso_head: ArrayLike) -> Capsule:
        """The neck capsule in the torso frame, from the neck base to a point inside the head."""
        R, t = _rt(T_torso_head)
        top = R @ (np.array([-0.015, 0.0, -0.06]) * self.head_scale) + t
        return Capsule(np.array([-0.005, 0.0, -0.04]), top, self.neck_radius_m,
                       Surface(LABEL_BODY, self.skin_bgr))


def _head_core(s: SubjectShape) -> tuple[Ellipsoid, Ellipsoid]:
    """Cranium and face ellipsoids (head frame)."""
    k = s.head_scale
    skin = Surface(LABEL_HEAD, s.skin_bgr)
    cranium = _ell((0.0, 0.0, 0.0), np.asarray(s.cranium_axes_m) * k, skin)
    face = _ell(np.array([0.028, 0.0, -0.045 * s.face_length]) * k,
                np.array([0.070, 0.062 * s.face_width, 0.082 * s.face_length]) * k, skin)
    return cranium, face


def head_parts(s: SubjectShape) -> Mapping[str, Ellipsoid]:
    """Named head primitives of ``s`` in the head frame (cached per subject, read-only)."""
    return _head_parts(s)


@lru_cache(maxsize=256)
def _head_parts(s: SubjectShape) -> Mapping[str, Ellipsoid]:
    k = s.head_scale
    cranium, face = _head_core(s)
    skin = Surface(LABEL_HEAD, s.skin_bgr)
    lips_bgr = (int(0.8 * s.skin_bgr[0]), int(0.8 * s.skin_bgr[1]), min(255, s.skin_bgr[2]))
    parts: dict[str, Ellipsoid] = {"cranium": cranium, "face": face}

    def front(y: float, z: float) -> float:
        return max(_front_x(cranium.centre_m, cranium.axes_m, y, z),
                   _front_x(face.centre_m, face.axes_m, y, z))

    z_brow = 0.024 * k
    ax_brow = 0.016 * k
    parts["brow"] = _ell((front(0.0, z_brow) + s.brow_m * k - ax_brow, 0.0, z_brow),
                         np.array([ax_brow, 0.052 * k * s.face_width, 0.012 * k]), skin)
    ax_cheek = 0.022 * k
    for side, sy in (("left", 1.0), ("right", -1.0)):
        y, z = sy * 0.044 * k * s.face_width, -0.035 * k * s.face_length
        parts[f"cheek_{side}"] = _ell((front(y, z) + s.cheek_m * k - ax_cheek, y, z),
                                      np.array([ax_cheek, 0.03, 0.025]) * k, skin)
    # nose: an ellipsoid tilted (tip forward-down) whose front-most point is the nose tip
    z_tip = -0.035 * k * s.face_length
    tip = np.array([front(0.0, z_tip) + s.nose_protrusion_m * k, 0.0, z_tip])
    nose = _ell((0.0, 0.0, 0.0), np.array([0.75 * s.nose_protrusion_m + 0.004, s.nose_width_m,
                                           s.nose_height_m]) * k, skin, R=rot_y(s.nose_tilt_rad))
    parts["nose"] = replace(nose, centre_m=tip - support_point(nose, (1.0, 0.0, 0.0)))
    z_mouth = -0.068 * k * s.face_length
    ax_lips = 0.016 * k
    parts["lips"] = _ell((front(0.0, z_mouth) + s.lips_m * k - ax_lips, 0.0, z_mouth),
                         np.array([ax_lips, 0.026 * k * s.face_width, 0.012 * k * s.face_length]),
                         Surface(LABEL_HEAD, lips_bgr))
    z_chin = -0.105 * k * s.face_length
    ax_chin = 0.022 * k
    parts["chin"] = _ell((front(0.0, z_chin) + s.chin_m * k - ax_chin, 0.0, z_chin),
                         np.array([ax_chin, 0.026 * k * s.face_width, 0.020 * k * s.face_length]),
                         skin)
    for side, sy in (("left", 1.0), ("right", -1.0)):
        parts[f"ear_{side}"] = _ell(
            np.array([-0.008, sy * 0.97 * s.cranium_axes_m[1], -0.012]) * k,
            np.array([0.028, 0.010, 0.033]) * k * s.ear_scale, skin,
            R=rot_z(-sy * s.ear_flare_rad) @ rot_y(0.25))
    if s.hair_style != "none":
        hair = Surface(LABEL_HEAD, s.hair_bgr, s.hair_dropout)
        t = s.hair_thickness_m
        a = 0.62
        parts["hair"] = _ell(np.array([-0.006, 0.0, 0.006]) * k,
                             np.asarray(s.cranium_axes_m) * k + t, hair,
                             keep=(np.array([np.sin(a), 0.0, -np.cos(a)]), s.hairline_m * k))
        if s.hair_style == "long":
            parts["hair_back"] = _ell(np.array([-0.045, 0.0, -0.07]) * k,
                                      np.array([0.065, 0.082, 0.105]) * k + t, hair,
                                      keep=(np.array([1.0, 0.0, 0.0]), -0.01 * k))
    return MappingProxyType(parts)


@lru_cache(maxsize=256)
def _body_parts(s: SubjectShape) -> tuple[Primitive, ...]:
    shirt = Surface(LABEL_BODY, s.shirt_bgr)
    w = s.shoulder_half_width_m
    r_sh, r_arm = 0.055, 0.045
    parts: list[Primitive] = [
        _ell((-0.005, 0.0, -0.24), (s.torso_half_depth_m, s.torso_half_width_m, 0.26), shirt),
        _ell((-0.03, 0.0, -0.02), (0.07, 0.8 * w, 0.065), shirt),
        Capsule(np.array([-0.025, w - r_sh, -0.035]), np.array([-0.025, -(w - r_sh), -0.035]),
                r_sh, shirt),
    ]
    for sy in (1.0, -1.0):
        parts.append(Capsule(np.array([-0.025, sy * (w - 0.04), -0.06]),
                             np.array([0.01, sy * (w - 0.01), -0.34]), r_arm, shirt))
    return tuple(parts)


def subject_shapes(n: int, seed: int) -> list[SubjectShape]:
    """``n`` varied subjects, deterministic for ``seed``; subject i depends only on (seed, i), so
    ``subject_shapes(k, s)`` is a prefix of ``subject_shapes(n, s)`` for k ≤ n."""
    return [_random_subject(np.random.default_rng([int(seed), i]), f"subject-{seed}-{i}")
            for i in range(int(n))]


_SKIN_TONES = ((185, 205, 240), (150, 180, 220), (110, 150, 200), (80, 115, 165), (50, 75, 115))
_HAIR_COLOURS = ((20, 22, 25), (30, 40, 60), (40, 70, 110), (90, 140, 190), (150, 150, 155))


def _random_subject(rng: np.random.Generator, name: str) -> SubjectShape:
    def u(lo: float, hi: float) -> float:
        return float(rng.uniform(lo, hi))

    style = HAIR_STYLES[int(rng.choice(3, p=[0.15, 0.55, 0.30]))]
    hair_i = int(rng.integers(len(_HAIR_COLOURS)))
    dark = hair_i <= 1
    skin_i = u(0, len(_SKIN_TONES) - 1)
    lo = int(skin_i)
    f = skin_i - lo
    skin = _bgr3(int(round((1 - f) * a + f * b)) for a, b in zip(_SKIN_TONES[lo],
                                                                _SKIN_TONES[lo + 1], strict=True))
    return SubjectShape(
        name=name,
        head_scale=u(0.90, 1.10),
        cranium_axes_m=_float3(float(a * u(0.94, 1.06)) for a in (0.095, 0.076, 0.093)),
        face_width=u(0.88, 1.12), face_length=u(0.9, 1.1),
        brow_m=u(0.003, 0.013),
        nose_protrusion_m=u(0.015, 0.030), nose_width_m=u(0.011, 0.019),
        nose_height_m=u(0.024, 0.035), nose_tilt_rad=u(-0.6, -0.3),
        cheek_m=u(0.004, 0.012), lips_m=u(0.005, 0.013), chin_m=u(0.012, 0.030),
        ear_scale=u(0.8, 1.2), ear_flare_rad=u(0.15, 0.6), eye_half_sep_m=u(0.029, 0.035),
        hair_style=style, hair_thickness_m=u(0.004, 0.022), hairline_m=u(-0.008, 0.016),
        hair_dropout=(u(0.3, 0.9) if dark else u(0.0, 0.1)) if style != "none" else 0.0,
        skin_bgr=skin, hair_bgr=_HAIR_COLOURS[hair_i],
        shirt_bgr=_bgr3(int(c) for c in rng.integers(30, 230, 3)),
        neck_radius_m=u(0.05, 0.066), neck_length_m=u(0.08, 0.12),
        shoulder_half_width_m=u(0.18, 0.24), torso_half_width_m=u(0.14, 0.19),
        torso_half_depth_m=u(0.09, 0.13),
    )


# --- chair, occluders, scene -------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Chair:
    """A chair: backrest box (centre = chair frame origin) and seat box, half sizes [m]."""

    T_cam_chair: Vec
    back_half_m: tuple[float, float, float] = (0.025, 0.23, 0.28)
    seat_half_m: tuple[float, float, float] = (0.23, 0.23, 0.04)
    seat_centre_m: tuple[float, float, float] = (0.23, 0.0, -0.40)
    bgr: tuple[int, int, int] = (60, 60, 60)

    def primitives(self) -> list[Primitive]:
        """Backrest and seat in the chair frame."""
        s = Surface(LABEL_SCENE, self.bgr)
        return [Box(np.zeros(3), np.asarray(self.back_half_m, float), np.eye(3), s),
                Box(np.asarray(self.seat_centre_m, float), np.asarray(self.seat_half_m, float),
                    np.eye(3), s)]


OCCLUDER_KINDS = ("sphere", "box", "hand")


@dataclass(frozen=True, eq=False)
class Occluder:
    """A hand or an object at ``T_cam_occ``. ``size_m``: sphere (radius, _, _); box half sizes;
    hand palm semi-axes (thickness, width, length incl. fingers), with a forearm along −z."""

    kind: str
    T_cam_occ: Vec
    size_m: tuple[float, float, float]
    bgr: tuple[int, int, int] = (60, 140, 200)

    def __post_init__(self) -> None:
        if self.kind not in OCCLUDER_KINDS:
            raise ValueError(f"occluder kind must be one of {OCCLUDER_KINDS}, not {self.kind!r}")

    def primitives(self) -> list[Primitive]:
        """The occluder's primitives in its own frame."""
        s = Surface(LABEL_OCCLUDER, self.bgr)
        a = np.asarray(self.size_m, float)
        if self.kind == "sphere":
            return [_ell(np.zeros(3), np.full(3, a[0]), s)]
        if self.kind == "box":
            return [Box(np.zeros(3), a, np.eye(3), s)]
        wrist = np.array([0.0, 0.0, -0.8 * a[2]])
        return [_ell(np.zeros(3), a, s),
                Capsule(wrist, wrist + np.array([0.0, 0.0, -0.25]), 0.032, s)]


def random_occluder(rng: np.random.Generator, subject: SubjectShape, T_cam_head: ArrayLike,
                    kind: str | None = None) -> Occluder:
    """An occluder 5–25 cm in front of the face, offset sideways so that it covers part of it."""
    T_cam_head = np.asarray(T_cam_head, float)
    face = pose_mul(T_cam_head, np.concatenate([subject.face_centre_head_m, [0, 0, 0, 1.0]]))[:3]
    to_cam = -face / np.linalg.norm(face)
    side = np.cross(to_cam, rng.normal(size=3))
    side /= np.linalg.norm(side)
    pos = face + rng.uniform(0.05, 0.25) * to_cam + rng.uniform(0.03, 0.10) * side
    kind = kind or OCCLUDER_KINDS[int(rng.integers(3))]
    q = rng.normal(size=4)
    R = quat_to_matrix(q / np.linalg.norm(q))
    if kind == "sphere":
        size = (float(rng.uniform(0.03, 0.07)),) * 3
        bgr = _bgr3(int(c) for c in rng.integers(20, 235, 3))
    elif kind == "box":
        size = _float3(float(v) for v in rng.uniform(0.015, 0.08, 3))
        bgr = _bgr3(int(c) for c in rng.integers(20, 235, 3))
    else:
        size = (0.014, float(rng.uniform(0.038, 0.048)), float(rng.uniform(0.08, 0.095)))
        bgr = subject.skin_bgr
        # palm roughly facing the camera, fingers roughly up in the image
        R = np.column_stack([to_cam, np.cross((0.0, -1.0, 0.0), to_cam), (0.0, -1.0, 0.0)])
        R[:, 1] /= np.linalg.norm(R[:, 1])
        R[:, 2] = np.cross(R[:, 0], R[:, 1])
        R = R @ rot_x(rng.uniform(-0.8, 0.8)) @ rot_y(rng.uniform(-0.4, 0.4))
    return Occluder(kind, make_pose(R, pos), size, bgr)


#: The body's orientation when it faces the camera: torso x → −z_cam, y → +x_cam, z → −y_cam.
R_CAM_FACING = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])


@dataclass(frozen=True, eq=False)
class Scene:
    """Everything but the head pose, in the camera frame.

    ``subject=None`` is an empty scene (no person; ``T_cam_torso`` is then unused).
    ``T_cam_torso`` (7,); the wall is the plane ``wall_normal_cam · p = wall_distance_m`` (normal
    pointing away from the camera; ``wall_distance_m=None`` for no wall); optional chair and
    occluders. The head pose ``T_cam_head`` is given to the renderer separately (see
    :meth:`head_pose` for a head sitting on the neck).
    """

    subject: SubjectShape | None
    T_cam_torso: Vec = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]))
    wall_distance_m: float | None = 2.0
    wall_normal_cam: tuple[float, float, float] = (0.0, 0.0, 1.0)
    chair: Chair | None = None
    occluders: tuple[Occluder, ...] = field(default=())
    wall_bgr: tuple[int, int, int] = (195, 200, 205)

    def __post_init__(self) -> None:
        T = np.asarray(self.T_cam_torso, float)
        if T.shape != (7,):
            raise ValueError(f"T_cam_torso must have shape (7,), not {T.shape}")
        object.__setattr__(self, "T_cam_torso", T)
        object.__setattr__(self, "occluders", tuple(self.occluders))

    @classmethod
    def facing(cls, subject: SubjectShape, head_position_cam_m: ArrayLike = (0.0, 0.0, 1.0), *,
               body_yaw_rad: float = 0.0, body_lean_rad: float = 0.0, wall_gap_m: float = 0.8,
               chair: bool = True, occluders: tuple[Occluder, ...] = ()) -> Scene:
        """A person facing the camera with the head centre (neck straight) at
        ``head_position_cam_m``; the body turned by ``body_yaw_rad`` about its z and leaning
        forward by ``body_lean_rad``; a fronto-parallel wall ``wall_gap_m`` behind the head."""
        head = np.asarray(head_position_cam_m, float)
        R_upright = R_CAM_FACING @ rot_z(body_yaw_rad)
        R = R_upright @ rot_y(body_lean_rad)
        t_torso_head = subject.T_torso_head()[:3]
        T_cam_torso = make_pose(R, head - R @ t_torso_head)
        ch = None
        if chair:
            back = np.array([-0.035 - subject.torso_half_depth_m - 0.025, 0.0, -0.26])
            ch = Chair(make_pose(R_upright, T_cam_torso[:3] + R_upright @ back))
        return cls(subject, T_cam_torso, float(head[2] + wall_gap_m), chair=ch,
                   occluders=tuple(occluders))

    def head_pose(self, yaw_rad: float = 0.0, pitch_rad: float = 0.0,
                  roll_rad: float = 0.0) -> Vec:
        """``T_cam_head`` (7,) for the head turned on the neck by yaw/pitch/roll [rad]."""
        if self.subject is None:
            raise ValueError("an empty scene (subject=None) has no head")
        return pose_mul(self.T_cam_torso, self.subject.T_torso_head(yaw_rad, pitch_rad, roll_rad))

    def with_occluders(self, occluders: tuple[Occluder, ...]) -> Scene:
        return replace(self, occluders=tuple(occluders))

    def transformed(self, T_new_cam: ArrayLike) -> Scene:
        """The same scene expressed in another camera frame ``new`` (e.g. the RGB camera)."""
        T_new_cam = np.asarray(T_new_cam, float)
        R, t = _rt(T_new_cam)
        wall = self.wall_distance_m
        n = R @ np.asarray(self.wall_normal_cam, float)
        if wall is not None:
            wall = float(wall + n @ t)
        chair = None if self.chair is None else replace(
            self.chair, T_cam_chair=pose_mul(T_new_cam, self.chair.T_cam_chair))
        occ = tuple(replace(o, T_cam_occ=pose_mul(T_new_cam, o.T_cam_occ)) for o in self.occluders)
        return replace(self, T_cam_torso=pose_mul(T_new_cam, self.T_cam_torso),
                       wall_distance_m=wall, wall_normal_cam=_float3(float(v) for v in n),
                       chair=chair, occluders=occ)


def scene_primitives(scene: Scene, T_cam_head: ArrayLike) -> list[Primitive]:
    """All primitives of ``scene`` with the head at ``T_cam_head``, in the camera frame."""
    T_cam_head = np.asarray(T_cam_head, float)
    s = scene.subject
    prims: list[Primitive] = []
    if s is not None:
        R_h, t_h = _rt(T_cam_head)
        R_t, t_t = _rt(scene.T_cam_torso)
        prims.extend(p.moved(R_h, t_h) for p in head_parts(s).values())
        T_torso_head = pose_mul(pose_inv(scene.T_cam_torso), T_cam_head)
        prims.append(s.neck_primitive(T_torso_head).moved(R_t, t_t))
        prims.extend(p.moved(R_t, t_t) for p in _body_parts(s))
    for occ in scene.occluders:
        R, t = _rt(occ.T_cam_occ)
        prims.extend(p.moved(R, t) for p in occ.primitives())
    if scene.chair is not None:
        R, t = _rt(scene.chair.T_cam_chair)
        prims.extend(p.moved(R, t) for p in scene.chair.primitives())
    if scene.wall_distance_m is not None:
        n = np.asarray(scene.wall_normal_cam, float)
        prims.append(Plane(n / np.linalg.norm(n), float(scene.wall_distance_m),
                           Surface(LABEL_SCENE, scene.wall_bgr)))
    return prims
