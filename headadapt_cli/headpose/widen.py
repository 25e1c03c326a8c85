"""Wider training frames: head shapes, depth cameras and occluders beyond the simulator's own.

The simulator's person (:mod:`headadapt_cli.sim.person`) draws every head from one construction
of ellipsoids over narrow ranges, seen by one camera (Kinect v1); a forest and a shape model
trained on that alone learn that construction. A widened frame (training only) changes, on top:

* **Shape.** Head scale 0.85–1.15, cranium and face proportions beyond the subject ranges; a
  smooth random displacement field on the head's surface (a sum of Gaussian bumps at random
  head-frame points, either sign, so never symmetric: asymmetry, bony ridges, flat backs of the
  head); hair volumes (a voluminous shell, a bun), long hair down the back, beards, glasses
  (rims, bridge, temples), caps (a dome cut above the brow, a brim). All of it is labelled
  head; the head frame (its centre) is the subject's.
* **Camera.** Besides Kinect v1 (:func:`~headadapt_cli.sim.kinect.apply_kinect_noise`, as
  rendered everywhere else):

  - *time of flight* (Kinect v2, Azure Kinect): co-located illumination (no shadow band), axial
    noise about 1.5 mm near 1 m growing slowly with depth (Fankhauser et al., "Kinect v2 for
    mobile robot navigation: evaluation and modeling", ICAR 2015; Tölgyessy et al.,
    "Evaluation of the Azure Kinect and its comparison to Kinect V1 and Kinect V2", Sensors
    21(2) 2021: below 2 mm in the narrow mode), many flying pixels at depth edges (mixed
    returns of foreground and background in one pixel) and multipath interference, which makes
    concave places (where a head meets the shoulder, a wall close behind) read too far
    (Sarbolandi, Lefloch & Kolb, "Kinect range sensing: structured-light versus
    time-of-flight Kinect", CVIU 139, 2015): here a bias proportional to how much nearer the
    surroundings are than the pixel;
  - *active stereo* (Intel RealSense D4xx): RMS depth error ``z²·s/(f·B)`` with subpixel
    accuracy ``s`` 0.05–0.12, focal length ``f`` and baseline ``B`` of the D415 / D435 (Intel,
    Grunnet-Jepsen et al., "Tuning depth cameras for best performance", 2018, and the D400
    series datasheet), correlated over the matching window (drawn at a quarter resolution),
    the occlusion band left of foreground objects (the right imager sits 5 cm to the right),
    and holes in blobs where matching fails (low texture), more at edges.

  The camera's intrinsics stay Kinect v1's: the forest's patches are metric.
* **Occlusion.** Hands and objects in front of the face as in the simulator, and cups (a
  capsule held near the mouth).
* **Negatives.** Frames without a person also get head-sized objects (ellipsoids, capsules,
  boxes of 4–20 cm at random orientations): blobs a forest trained on heads alone takes for one.

:func:`widened_head_distance` gives the same widened head as a distance field, for the shape
model (:mod:`.simshape`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from headadapt_cli.camera import PinholeCamera
from headadapt_cli.geometry import quat_to_matrix
from headadapt_cli.sim.kinect import KinectNoise, apply_kinect_noise, ray_grid
from headadapt_cli.sim.person import (
    LABEL_HEAD,
    LABEL_OCCLUDER,
    LABEL_SCENE,
    Box,
    Capsule,
    Ellipsoid,
    Scene,
    SubjectShape,
    Surface,
    rot_y,
    rot_z,
)

F32 = NDArray[np.float32]

#: The depth cameras of widened frames.
CAMERAS = ("kinect_v1", "tof", "stereo")

#: Kinect v2 / Azure Kinect: no projector shadow, more flying pixels, no disparity steps (the
#: axial noise and multipath are added after, :func:`tof_depth`).
TOF_NOISE = KinectNoise(lateral_sigma_px=0.5, axial=False, quantize=False, shadows=False,
                        grazing_deg=78.0, mixed_prob=0.55, edge_drop_prob=0.15,
                        edge_jump_m=0.03, min_range_m=0.5, max_range_m=4.5, invalid_columns=0)
#: RealSense D4xx: the occlusion band of a 5 cm baseline, edge fattening (the axial noise and
#: the holes are added after, :func:`stereo_depth`).
STEREO_NOISE = KinectNoise(lateral_sigma_px=1.0, axial=False, quantize=False, shadows=True,
                           baseline_m=0.05, grazing_deg=72.0, mixed_prob=0.2,
                           edge_drop_prob=0.35, min_range_m=0.3, max_range_m=3.0,
                           invalid_columns=0)
#: (focal length [px] at 640 px width, baseline [m]) of the D435 and the D415.
STEREO_MODELS = ((383.0, 0.050), (600.0, 0.055))


@dataclass(frozen=True)
class Widening:
    """How training frames are widened (see the module docstring): the ``fraction`` of frames
    widened (the rest are the simulator's own); per widened head the scale range, the spread of
    the cranium / face proportions (± fraction), ``n_bumps`` displacement bumps of up to
    ``bump_m`` [m], and the chances of a hair volume, a beard, glasses, long hair and a cap;
    the cameras' chances (order of :data:`CAMERAS`); the chance of an occluder (a quarter of
    them cups); head-sized objects in frames without a person (``max_blobs``)."""

    fraction: float = 0.75
    scale_range: tuple[float, float] = (0.85, 1.15)
    proportion: float = 0.12
    n_bumps: int = 10
    bump_m: float = 0.007
    hair_volume_prob: float = 0.3
    beard_prob: float = 0.25
    glasses_prob: float = 0.25
    long_hair_prob: float = 0.15
    cap_prob: float = 0.15
    camera_probs: tuple[float, float, float] = (0.34, 0.33, 0.33)
    occlusion_prob: float = 0.25
    max_blobs: int = 3


@dataclass(frozen=True, eq=False)
class HeadExtras:
    """What widening adds to one head, in the head frame: primitives (hair volume, beard,
    glasses, long hair, cap) and displacement bumps ``centres_m`` (k, 3), ``sigma_m`` (k,),
    ``amp_m`` (k,)."""

    prims: tuple[Ellipsoid | Capsule, ...]
    centres_m: NDArray[np.float64]
    sigma_m: NDArray[np.float64]
    amp_m: NDArray[np.float64]

    def displacement_m(self, q: NDArray) -> NDArray:
        """Outward displacement [m] of the surface at head-frame points ``q`` (..., 3)."""
        d = np.zeros(q.shape[:-1])
        for c, s, a in zip(self.centres_m, self.sigma_m, self.amp_m, strict=True):
            d += a * np.exp(-((q - c) ** 2).sum(-1) / (2.0 * s * s))
        return d


def widen_subject(rng: np.random.Generator, s: SubjectShape, w: Widening) -> SubjectShape:
    """``s`` with a head scale over ``w.scale_range`` and proportions beyond the subject
    ranges."""
    p = w.proportion
    return replace(
        s, head_scale=float(rng.uniform(*w.scale_range)),
        cranium_axes_m=tuple(float(a * rng.uniform(1 - p, 1 + p))    # type: ignore[arg-type]
                             for a in s.cranium_axes_m),
        face_width=float(s.face_width * rng.uniform(1 - p, 1 + p)),
        face_length=float(s.face_length * rng.uniform(1 - p, 1 + p)),
        nose_protrusion_m=float(rng.uniform(0.010, 0.036)),
        chin_m=float(rng.uniform(0.006, 0.036)),
        ear_scale=float(rng.uniform(0.6, 1.3)))


def random_extras(rng: np.random.Generator, s: SubjectShape, w: Widening) -> HeadExtras:
    """Hair volume, beard, glasses, displacement bumps, long hair and a cap (each by its
    chance) of ``s``, drawn in that order."""
    k = s.head_scale
    ax = np.asarray(s.cranium_axes_m) * k
    prims: list[Ellipsoid | Capsule] = []
    dark = (int(rng.integers(15, 60)),) * 3
    if rng.random() < w.hair_volume_prob:
        hair = Surface(LABEL_HEAD, dark, float(rng.uniform(0.0, 0.8)))
        if rng.random() < 0.7:     # a voluminous shell over the cranium, cut at the hairline
            a = rng.uniform(0.45, 0.8)
            prims.append(Ellipsoid(np.array([-0.012, 0.0, 0.012]) * k,
                                   ax * rng.uniform(1.12, 1.4, 3), np.eye(3), hair,
                                   (np.array([np.sin(a), 0.0, -np.cos(a)]), 0.01 * k)))
        else:                      # a bun at the back or on top
            el = rng.uniform(-0.2, 1.2)
            c = np.array([-np.cos(el), 0.0, np.sin(el)]) * (ax[0] + 0.01)
            prims.append(Ellipsoid(c, np.full(3, rng.uniform(0.03, 0.05)) * k, np.eye(3), hair))
    if rng.random() < w.beard_prob:
        beard = Surface(LABEL_HEAD, dark, float(rng.uniform(0.0, 0.6)))
        m = s.mouth_head_m
        prims.append(Ellipsoid(m + np.array([-0.025, 0.0, -0.03]) * k,
                               np.array([rng.uniform(0.035, 0.055), rng.uniform(0.05, 0.068),
                                         rng.uniform(0.03, 0.05)]) * k,
                               rot_y(rng.uniform(-0.4, 0.1)), beard,
                               (np.array([0.0, 0.0, 1.0]), float(m[2] + 0.01 * k))))
    if rng.random() < w.glasses_prob:
        frame = Surface(LABEL_HEAD, (30, 30, 30))
        fwd = rng.uniform(0.010, 0.018) * k
        rim = rng.uniform(0.0015, 0.004)
        lens = np.array([rim, rng.uniform(0.018, 0.026), rng.uniform(0.012, 0.02)]) * k
        eyes = [s.eye_head_m(side) + np.array([fwd, 0.0, 0.0]) for side in ("left", "right")]
        for e in eyes:
            prims.append(Ellipsoid(e, lens, np.eye(3), frame))
            sy = np.sign(e[1])
            hinge = e + np.array([-0.004, sy * lens[1], 0.002])
            ear = np.array([-0.03 * k, sy * (ax[1] + 0.006), e[2] - 0.005])
            prims.append(Capsule(hinge, ear, 0.0025, frame))
        prims.append(Capsule(eyes[0] - np.array([0, lens[1], -0.004]),
                             eyes[1] + np.array([0, lens[1], 0.004]), 0.002, frame))
    n = w.n_bumps
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    centres = d * ax * rng.uniform(0.8, 1.1, (n, 1))
    sigma, amp = rng.uniform(0.015, 0.045, n) * k, rng.uniform(-1.0, 1.0, n) * w.bump_m
    if rng.random() < w.long_hair_prob:   # behind the head, down to the neck
        hair = Surface(LABEL_HEAD, dark, float(rng.uniform(0.0, 0.8)))
        prims.append(Ellipsoid(np.array([-0.8 * ax[0], 0.0, -0.07 * k]),
                               np.array([rng.uniform(0.05, 0.07) * k,
                                         ax[1] * rng.uniform(0.95, 1.15),
                                         rng.uniform(0.1, 0.13) * k]), np.eye(3), hair,
                               (np.array([1.0, 0.0, 0.0]), -0.02 * k)))
    if rng.random() < w.cap_prob:         # a dome over the cranium cut above the brow, a brim
        cloth = Surface(LABEL_HEAD, (int(rng.integers(20, 220)),) * 3)
        tilt = rng.uniform(0.15, 0.4)     # the cut rises towards the front
        z_front = float(s.eyes_centre_head_m[2]) + rng.uniform(0.03, 0.045) * k
        cut = np.array([np.sin(tilt), 0.0, -np.cos(tilt)])
        prims.append(Ellipsoid(np.array([-0.005, 0.0, 0.01]) * k, ax * rng.uniform(1.04, 1.1, 3),
                               np.eye(3), cloth,
                               (cut, float(np.sin(tilt) * ax[0] - np.cos(tilt) * z_front))))
        prims.append(Ellipsoid(np.array([0.9 * ax[0] + 0.02 * k, 0.0, z_front]),
                               np.array([rng.uniform(0.04, 0.07), rng.uniform(0.07, 0.09),
                                         0.005]) * k, rot_y(rng.uniform(0.0, 0.3)), cloth))
    return HeadExtras(tuple(prims), centres, sigma, amp)


def ellipsoid_distance(e: Ellipsoid, q: NDArray) -> NDArray:
    """Approximate signed distance [m] of points ``q`` (..., 3) to ``e`` (cut by its ``keep``
    half-space): ``k₀(k₀ − 1)/k₁`` with ``k₀ = |p/a|``, ``k₁ = |p/a²|`` in its own axes (exact
    on the surface, close near it)."""
    p = (q - e.centre_m) @ e.R
    k0 = np.linalg.norm(p / e.axes_m, axis=-1)
    k1 = np.maximum(np.linalg.norm(p / e.axes_m ** 2, axis=-1), 1e-9)
    d = k0 * (k0 - 1.0) / k1
    if e.keep is not None:
        n, o = e.keep
        d = np.maximum(d, q @ n - o)
    return d


def _capsule_distance(c: Capsule, q: NDArray) -> NDArray:
    ab = c.p1_m - c.p0_m
    t = np.clip(((q - c.p0_m) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.linalg.norm(q - c.p0_m - t[..., None] * ab, axis=-1) - c.radius_m


def widened_head_distance(head_m: NDArray, extras: HeadExtras, q: NDArray,
                          band_m: float = 0.06) -> NDArray:
    """The signed distance [m] of the widened head at head-frame points ``q`` (..., 3), from
    ``head_m`` that of the subject's own head there: the union with the extra primitives,
    moved by the displacement field; evaluated within ``band_m`` of the surfaces only (inf
    beyond)."""
    flat = q.reshape(-1, 3)
    d = np.array(head_m, float).reshape(-1)
    for p in extras.prims:
        if isinstance(p, Ellipsoid):
            c, r = p.centre_m, float(np.max(p.axes_m))
        else:
            c = 0.5 * (p.p0_m + p.p1_m)
            r = 0.5 * float(np.linalg.norm(p.p1_m - p.p0_m)) + p.radius_m
        near = np.flatnonzero(((flat - c) ** 2).sum(-1) < (r + band_m) ** 2)
        dp = (ellipsoid_distance(p, flat[near]) if isinstance(p, Ellipsoid)
              else _capsule_distance(p, flat[near]))
        d[near] = np.minimum(d[near], dp)
    band = np.flatnonzero(np.abs(d) < band_m)
    d[band] -= extras.displacement_m(flat[band])
    return d.reshape(q.shape[:-1])


def random_cup(rng: np.random.Generator, s: SubjectShape, T_cam_head: NDArray) -> Capsule:
    """A cup (a capsule of 3–4.5 cm radius, upright in the image) held before the lower face."""
    R = quat_to_matrix(T_cam_head[3:])
    mouth = R @ s.mouth_head_m + T_cam_head[:3]
    to_cam = -mouth / np.linalg.norm(mouth)
    c = mouth + rng.uniform(0.05, 0.14) * to_cam + np.array([rng.uniform(-0.06, 0.06),
                                                             rng.uniform(0.0, 0.06), 0.0])
    axis = rot_z(rng.uniform(-0.4, 0.4)) @ np.array([0.0, 1.0, 0.0])
    half = rng.uniform(0.02, 0.04)
    return Capsule(c - half * axis, c + half * axis, float(rng.uniform(0.03, 0.045)),
                   Surface(LABEL_OCCLUDER, (200, 200, 200)))


def random_blobs(rng: np.random.Generator, n: int) -> list[Ellipsoid | Capsule | Box]:
    """``n`` head-sized objects (4–20 cm) 0.6–2 m in front of the camera, labelled scene."""
    out: list[Ellipsoid | Capsule | Box] = []
    surf = Surface(LABEL_SCENE, (120, 120, 120))
    for _ in range(n):
        z = rng.uniform(0.6, 2.0)
        c = np.array([rng.uniform(-0.35, 0.35) * z, rng.uniform(-0.25, 0.25) * z, z])
        q = rng.normal(size=4)
        R = quat_to_matrix(q / np.linalg.norm(q))
        kind = int(rng.integers(3))
        if kind == 0:
            out.append(Ellipsoid(c, rng.uniform(0.04, 0.2, 3), R, surf))
        elif kind == 1:
            a = R[:, 0] * rng.uniform(0.02, 0.12)
            out.append(Capsule(c - a, c + a, float(rng.uniform(0.03, 0.12)), surf))
        else:
            out.append(Box(c, rng.uniform(0.03, 0.15, 3), R, surf))
    return out


def displace_head(camera: PinholeCamera, z: F32, pid: NDArray[np.uint8], head_ids: NDArray,
                  cos: F32, extras: HeadExtras, T_cam_head: NDArray) -> None:
    """In place: the head's pixels (primitive ids ``head_ids``) moved along their rays by the
    displacement field (outward over the incidence cosine, at most three times)."""
    m = np.isin(pid, head_ids) & np.isfinite(z)
    if not m.any():
        return
    g = ray_grid(camera)
    v, u = np.nonzero(m)
    zz = z[v, u].astype(float)
    p = np.stack([g.xs[u] * zz, g.ys[v] * zz, zz], axis=1)
    q = (p - T_cam_head[:3]) @ quat_to_matrix(T_cam_head[3:])
    dz = extras.displacement_m(q) / np.maximum(cos[v, u], 1.0 / 3.0) / g.norm[v, u]
    z[v, u] = (zz - dz).astype(np.float32)


def _box_mean(a: NDArray, r: int) -> NDArray:
    from scipy.ndimage import uniform_filter

    return uniform_filter(a, size=2 * r + 1, mode="nearest")


def tof_depth(camera: PinholeCamera, z: F32, cos: F32, hair: F32 | None,
              rng: np.random.Generator) -> tuple[F32, NDArray | None]:
    """Time-of-flight depth [m] (NaN = no return) of exact depth ``z`` (inf = nothing), and the
    source index of the lateral jitter (as :func:`~headadapt_cli.sim.kinect.apply_kinect_noise`):
    :data:`TOF_NOISE`, then multipath and axial noise ``1.2 mm + 0.8 mm·z²``."""
    depth, src = apply_kinect_noise(camera, z, cos, hair, rng, TOF_NOISE)
    ok = np.isfinite(depth)
    zf = np.where(ok, depth, 0.0).astype(np.float64)
    # multipath: nearer surroundings (a concave place) push the reading back
    w = _box_mean(ok.astype(np.float64), 7)
    mean = _box_mean(zf, 7) / np.maximum(w, 1e-6)
    bias = np.clip(zf - mean, -0.03, 0.0) * -rng.uniform(0.15, 0.5)
    sigma = 0.0012 + 0.0008 * zf * zf
    out = zf + bias + sigma * rng.standard_normal(zf.shape)
    return np.where(ok, out, np.nan).astype(np.float32), src


def stereo_depth(camera: PinholeCamera, z: F32, cos: F32, hair: F32 | None,
                 rng: np.random.Generator) -> tuple[F32, NDArray | None]:
    """Active-stereo depth [m] (NaN = no return) of exact depth ``z`` (inf = nothing), and the
    source index of the lateral jitter: :data:`STEREO_NOISE`, then the RMS error ``z²·s/(f·B)``
    of one of :data:`STEREO_MODELS` (part of it correlated over 4x4 pixels) and the holes."""
    depth, src = apply_kinect_noise(camera, z, cos, hair, rng, STEREO_NOISE)
    H, W = depth.shape
    f_px, base_m = STEREO_MODELS[int(rng.integers(len(STEREO_MODELS)))]
    f_px *= W / 640.0
    sub = rng.uniform(0.05, 0.12)
    ok = np.isfinite(depth)
    zf = np.where(ok, depth, 0.0).astype(np.float64)
    coarse = rng.standard_normal(((H + 3) // 4, (W + 3) // 4))
    corr = np.kron(coarse, np.ones((4, 4)))[:H, :W]
    n = 0.8 * corr + 0.6 * rng.standard_normal((H, W))
    out = zf + zf * zf * sub / (f_px * base_m) * n
    # holes where matching fails: blobs of a smooth random field, more near depth edges
    blob = _box_mean(rng.standard_normal(((H + 7) // 8, (W + 7) // 8)), 1)
    blob = np.kron(blob, np.ones((8, 8)))[:H, :W]
    edge = np.abs(zf - _box_mean(zf, 2)) > 0.03
    lost = blob > np.quantile(blob, 1.0 - rng.uniform(0.0, 0.08))
    lost |= edge & (rng.random((H, W)) < 0.3)
    return np.where(ok & ~lost, out, np.nan).astype(np.float32), src


def render_widened(camera: PinholeCamera, scene: Scene, T_cam_head: NDArray,
                   rng: np.random.Generator, w: Widening, extras: HeadExtras | None,
                   extra_prims: list) -> tuple[F32, NDArray]:
    """Depth [m] (NaN = no return) and per-pixel labels of ``scene`` with the head at
    ``T_cam_head``, its ``extras`` (None: a frame without a person) and ``extra_prims`` (camera
    frame), through a camera drawn by ``w.camera_probs``."""
    from headadapt_cli.sim.person import scene_primitives
    from headadapt_cli.sim.render import cast_primitives

    R, t = quat_to_matrix(T_cam_head[3:]), T_cam_head[:3]
    prims = scene_primitives(scene, T_cam_head)
    n_own = len(head_prims_of(scene))
    head_ids = np.arange(1, n_own + 1)
    if extras is not None:
        start = len(prims)
        prims = prims + [p.moved(R, t) for p in extras.prims]
        head_ids = np.concatenate([head_ids, np.arange(start + 1, len(prims) + 1)])
    prims = prims + list(extra_prims)
    z, pid, cos = cast_primitives(camera, prims, need_cos=True)
    assert cos is not None
    if extras is not None:
        displace_head(camera, z, pid, head_ids, cos, extras, T_cam_head)
    label_of = np.array([0] + [p.surface.label for p in prims], np.uint8)
    drop_of = np.array([0.0] + [p.surface.dropout for p in prims], np.float32)
    hair = np.take(drop_of, pid) if drop_of.any() else None
    kind = CAMERAS[int(rng.choice(len(CAMERAS), p=np.asarray(w.camera_probs) /
                                  sum(w.camera_probs)))]
    if kind == "tof":
        depth, src = tof_depth(camera, z, cos, hair, rng)
    elif kind == "stereo":
        depth, src = stereo_depth(camera, z, cos, hair, rng)
    else:
        depth, src = apply_kinect_noise(camera, z, cos, hair, rng)
    if src is not None:
        pid = np.take(pid, src)
    return depth, np.take(label_of, pid)


def head_prims_of(scene: Scene) -> list:
    """The head primitives of the scene's subject (the first ones of ``scene_primitives``)."""
    from headadapt_cli.sim.person import head_parts

    return [] if scene.subject is None else list(head_parts(scene.subject).values())
