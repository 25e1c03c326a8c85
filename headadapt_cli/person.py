"""The person beside the robot as geometry: head, neck, shoulders and torso in ``base``, hung
from the head pose that a run uses at each sample, and the limits the arm keeps from them.

The body is placed from the head pose alone (nothing else of the person is tracked):

- ``head``: an ellipsoid at the head centre in the ``head`` frame (x out of the face, z up),
  large enough to hold the nose, the ears and the chin of an adult.
- ``neck``: a capsule from under the head (in the ``head`` frame, so it tilts with it) down to
  the base of the neck in the *upright* frame ``U`` — origin at the head centre, z the base's
  z (up), x the head's forward direction made horizontal (the head's yaw only): the body hangs
  below the head, upright, facing where the head faces.
- ``shoulders``: a capsule across the shoulders in ``U``; ``torso``: a capsule down the chest
  in ``U``.

Dimensions come from :class:`BodyDimensions` (an average adult, rounded up), overridable by a
TOML file (``[body]`` and ``[limits]`` tables, keys = field names, :func:`load_person`).
Units: metres, seconds, degrees where named ``_deg``.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numba
import numpy as np

from headadapt_cli.errors import UsageError
from headadapt_cli.ranges import NON_NEGATIVE, POSITIVE, Range, fmt_value
from headadapt_cli.tomlfile import read_toml

log = logging.getLogger(__name__)

#: the body parts, in the order of every per-part array
PARTS = ("head", "neck", "shoulders", "torso")
#: a body dimension: positive, within a metre
BODY_LENGTH_M = Range(0.0, 1.0, lo_open=True, unit="m")
#: a body offset (may be negative), within a metre
BODY_OFFSET_M = Range(-1.0, 1.0, unit="m")


@dataclass(frozen=True)
class BodyDimensions:
    """An average adult, each size rounded up [m]. ``head_semi_axes_m``: x (to the nose tip),
    y (to the ears), z (to the chin and crown); the neck from ``neck_top_m`` (head frame) to
    ``neck_base_m`` (upright frame ``U``); the shoulders at height ``shoulder_z_m`` and depth
    ``shoulder_x_m`` in ``U``, ``shoulder_half_width_m`` to each side; the torso from
    ``torso_top_z_m`` to ``torso_bottom_z_m`` at depth ``torso_x_m`` in ``U``."""

    head_semi_axes_m: tuple[float, float, float] = (0.115, 0.085, 0.13)
    neck_top_m: tuple[float, float, float] = (-0.025, 0.0, -0.10)
    neck_base_m: tuple[float, float, float] = (-0.02, 0.0, -0.21)
    neck_radius_m: float = 0.058
    shoulder_x_m: float = -0.03
    shoulder_z_m: float = -0.25
    shoulder_half_width_m: float = 0.19
    shoulder_radius_m: float = 0.065
    torso_x_m: float = -0.04
    torso_top_z_m: float = -0.32
    torso_bottom_z_m: float = -0.75
    torso_radius_m: float = 0.16


@dataclass(frozen=True)
class PersonLimits:
    """What the arm keeps from the person. ``keep_out_margin_m``: the least distance of any
    robot part (links, held object) from any body part; ``near_face_radius_m`` and
    ``near_face_speed_mps``: within that distance of the head, the tool's speed and its closing
    speed toward the head stay at or under the cap; ``contact_zone_radius_m`` and
    ``contact_cone_deg``: where a task has a contact zone (the lips for ``bottle``), the held
    object may come closer than the margin there, the tool's task point within the cone's
    half-angle of the demonstrated approach direction. The zone's 8 cm take in the nose tip and
    the chin: a bottle tilted to the lips passes within a few cm of both."""

    keep_out_margin_m: float = 0.05
    near_face_radius_m: float = 0.15
    near_face_speed_mps: float = 0.15
    contact_zone_radius_m: float = 0.08
    contact_cone_deg: float = 30.0


_BODY_RANGES: dict[str, Range] = {
    "neck_radius_m": BODY_LENGTH_M, "shoulder_half_width_m": BODY_LENGTH_M,
    "shoulder_radius_m": BODY_LENGTH_M, "torso_radius_m": BODY_LENGTH_M,
    "shoulder_x_m": BODY_OFFSET_M, "shoulder_z_m": BODY_OFFSET_M, "torso_x_m": BODY_OFFSET_M,
    "torso_top_z_m": BODY_OFFSET_M, "torso_bottom_z_m": BODY_OFFSET_M}
_POINT_FIELDS = {"head_semi_axes_m": BODY_LENGTH_M, "neck_top_m": BODY_OFFSET_M,
                 "neck_base_m": BODY_OFFSET_M}
_LIMIT_RANGES: dict[str, Range] = {
    "keep_out_margin_m": NON_NEGATIVE, "near_face_radius_m": NON_NEGATIVE,
    "near_face_speed_mps": POSITIVE, "contact_zone_radius_m": NON_NEGATIVE,
    "contact_cone_deg": Range(0.0, 90.0, unit="°")}


@dataclass(frozen=True)
class Person:
    """The person's body and the limits kept from it; ``source``: the TOML file, or
    ``"adult default"``."""

    body: BodyDimensions = BodyDimensions()
    limits: PersonLimits = PersonLimits()
    source: str = "adult default"


@dataclass(frozen=True)
class BodyPose:
    """The body at M samples, in ``base``: the head ellipsoid ``head_R`` (M, 3, 3) and
    ``head_p_m`` (M, 3) with ``head_semi_axes_m`` (3,); the capsules ``neck``, ``shoulders``,
    ``torso`` as end points ``capsule_a_m``, ``capsule_b_m`` (M, 3, 3: sample, capsule, xyz)
    and radii ``capsule_radius_m`` (3,), in :data:`PARTS` order after the head."""

    head_R: np.ndarray
    head_p_m: np.ndarray
    head_semi_axes_m: np.ndarray
    capsule_a_m: np.ndarray
    capsule_b_m: np.ndarray
    capsule_radius_m: np.ndarray


@numba.njit(cache=True)
def place_body(T: np.ndarray, layout: np.ndarray, R: np.ndarray, A: np.ndarray,
               B: np.ndarray) -> None:
    """One sample of the body in ``base`` from the head pose ``T`` (7,): ``R`` (3, 3) ← the
    head's rotation, ``A``, ``B`` (3, 3) ← the end points of the neck, shoulder and torso
    capsules; ``layout`` (12,) the body's points (:func:`body_layout`).

    The upright frame ``U``: z up, x the head's forward direction made horizontal (its yaw); a
    head looking straight up or down keeps the forward direction of its z axis instead."""
    x, y, z, w = T[3], T[4], T[5], T[6]
    R[0, 0] = 1 - 2 * (y * y + z * z)
    R[0, 1] = 2 * (x * y - z * w)
    R[0, 2] = 2 * (x * z + y * w)
    R[1, 0] = 2 * (x * y + z * w)
    R[1, 1] = 1 - 2 * (x * x + z * z)
    R[1, 2] = 2 * (y * z - x * w)
    R[2, 0] = 2 * (x * z - y * w)
    R[2, 1] = 2 * (y * z + x * w)
    R[2, 2] = 1 - 2 * (x * x + y * y)
    fx, fy = R[0, 0], R[1, 0]
    if math.sqrt(fx * fx + fy * fy) < 0.2:
        sign = 1.0 if R[2, 0] > 0 else (-1.0 if R[2, 0] < 0 else 0.0)
        fx, fy = -R[0, 2] * sign, -R[1, 2] * sign
    n = max(math.sqrt(fx * fx + fy * fy), 1e-12)
    fx, fy = fx / n, fy / n
    # U's columns: (fx, fy, 0), (−fy, fx, 0) (z × forward), (0, 0, 1)
    for i in range(3):
        A[0, i] = T[i] + R[i, 0] * layout[0] + R[i, 1] * layout[1] + R[i, 2] * layout[2]
    for c, (u, v, h) in enumerate(((layout[3], layout[4], layout[5]),
                                   (layout[6], -layout[7], layout[8]),
                                   (layout[6], layout[7], layout[8]),
                                   (layout[9], 0.0, layout[10]),
                                   (layout[9], 0.0, layout[11]))):
        px = T[0] + fx * u - fy * v
        py = T[1] + fy * u + fx * v
        pz = T[2] + h
        if c == 0:
            B[0, 0], B[0, 1], B[0, 2] = px, py, pz
        elif c % 2 == 1:
            A[(c + 1) // 2, 0], A[(c + 1) // 2, 1], A[(c + 1) // 2, 2] = px, py, pz
        else:
            B[c // 2, 0], B[c // 2, 1], B[c // 2, 2] = px, py, pz


@numba.njit(cache=True)
def _place_bodies(T: np.ndarray, layout: np.ndarray, R: np.ndarray, A: np.ndarray,
                  B: np.ndarray) -> None:
    for m in range(T.shape[0]):
        place_body(T[m], layout, R[m], A[m], B[m])


def body_layout(body: BodyDimensions) -> np.ndarray:
    """The body's points as :func:`place_body` takes them (12,): the neck's top (head frame)
    and base (``U``), the shoulders' depth, half width and height, the torso's depth, top and
    bottom (``U``)."""
    return np.array([*body.neck_top_m, *body.neck_base_m, body.shoulder_x_m,
                     body.shoulder_half_width_m, body.shoulder_z_m, body.torso_x_m,
                     body.torso_top_z_m, body.torso_bottom_z_m], dtype=float)


def body_pose(body: BodyDimensions, T_base_head: np.ndarray) -> BodyPose:
    """The body in ``base`` at every head pose ``T_base_head`` (M, 7)."""
    T = np.ascontiguousarray(np.atleast_2d(np.asarray(T_base_head, dtype=float)))
    M = len(T)
    R = np.empty((M, 3, 3))
    A = np.empty((M, 3, 3))
    B = np.empty((M, 3, 3))
    _place_bodies(T, body_layout(body), R, A, B)
    return BodyPose(head_R=R, head_p_m=T[:, :3], head_semi_axes_m=np.asarray(body.head_semi_axes_m),
                    capsule_a_m=A, capsule_b_m=B,
                    capsule_radius_m=np.array([body.neck_radius_m, body.shoulder_radius_m,
                                               body.torso_radius_m]))


def load_person(path: str | Path | None) -> Person:
    """The adult default, or the dimensions and limits of a TOML file: ``[body]`` keys are
    :class:`BodyDimensions` fields, ``[limits]`` keys :class:`PersonLimits` fields. An unknown
    table or key, or a value of the wrong kind or out of its range, is a UsageError naming the
    file and the key."""
    if path is None:
        return Person()
    path = Path(path)
    data = read_toml(path, "person file", ("body", "limits"), error=UsageError)
    body = _table(path, data, "body", BodyDimensions())
    limits = _table(path, data, "limits", PersonLimits())
    if body.torso_bottom_z_m >= body.torso_top_z_m:
        raise UsageError("body.torso_bottom_z_m must lie below torso_top_z_m", path=path)
    person = Person(body, limits, str(path))
    log.info("person from %s: %s; %s", path, body, limits)
    return person


def _table(path: Path, data: dict[str, Any], name: str, default: Any) -> Any:
    table = data.get(name, {})
    if not isinstance(table, dict):
        raise UsageError(f"{name} must be a table ([{name}])", path=path)
    names = {f.name for f in dataclasses.fields(default)}
    unknown = set(table) - names
    if unknown:
        raise UsageError(f"unknown {name} key(s) {', '.join(sorted(unknown))}; known: "
                         f"{', '.join(sorted(names))}", path=path)
    values: dict[str, Any] = {}
    for key, value in table.items():
        if key in _POINT_FIELDS:
            ok = (isinstance(value, list) and len(value) == 3
                  and all(_POINT_FIELDS[key].problem(v) is None for v in value))
            if not ok:
                raise UsageError(f"{name}.{key} = {fmt_value(value)}: must be three numbers "
                                 f"{_POINT_FIELDS[key].describe()}", path=path)
            values[key] = tuple(float(v) for v in value)
            continue
        accepted = _BODY_RANGES.get(key) or _LIMIT_RANGES[key]
        problem = accepted.problem(value)
        if problem is not None:
            raise UsageError(f"{name}.{key} = {fmt_value(value)}: {problem}", path=path)
        values[key] = float(value)
    return dataclasses.replace(default, **values)


def cone_cos(limits: PersonLimits) -> float:
    """The cosine of the contact cone's half-angle."""
    return math.cos(math.radians(limits.contact_cone_deg))
