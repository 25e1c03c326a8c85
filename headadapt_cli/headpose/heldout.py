"""A second, independent family of heads, for measuring the head-pose estimator only.

The training frames and the head shape model come from the simulator's person
(:mod:`headadapt_cli.sim.person`: unions of ellipsoids drawn from its own distributions). This
module builds heads another way and shares none of that code or those parameters: each head is a
signed distance field composed, with smooth unions and subtractions, of superellipsoids (a boxier
cranium, a face and jaw of their own proportions), a rounded cone for the nose, capsules for the
brow and lips, sunken eye sockets, flattened ear discs, and optionally a hair volume (short, a
volume, long at the back), a beard, glasses (torus rims, bridge and temples) and a cap with a
brim; a neck and an upright torso carry it. Depth is found by sphere tracing the field (the
torso and a wall are analytic), then goes through the Kinect v1 noise model of
:func:`headadapt_cli.sim.kinect.apply_kinect_noise` -- the same depth camera model as the
training frames, nothing else shared.

Nothing in training, in the shape model or in the tuning of settings may import this module
(``tests/test_headpose_heldout.py`` checks); it is for ``bench/bench_headpose.py`` and tests.

The head frame of this family has its origin at the centre of the cranium's superellipsoid; the
simulator puts its head centre elsewhere, so a constant head-frame offset between the two is
expected (the bench measures and prints it, and removes it before the centre figure).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from headadapt_cli.camera import PinholeCamera
from headadapt_cli.geometry import matrix_to_quat, quat_to_matrix
from headadapt_cli.headpose.frames import R_FRONTAL, matrix_from_ypr, ypr_from_matrix
from headadapt_cli.sim.kinect import apply_kinect_noise, kinect_depth_camera

F64 = NDArray[np.float64]

#: Hair styles of the family (``none``: bald).
HAIR_STYLES = ("none", "short", "volume", "long")


@dataclass(frozen=True)
class HeldoutHead:
    """One head of the family, head frame (x forward, y left, z up) [m] before ``scale``."""

    scale: float
    cranium_axes_m: tuple[float, float, float]
    cranium_exp: float
    face_axes_m: tuple[float, float, float]
    face_centre_m: tuple[float, float, float]
    face_exp: float
    jaw_axes_m: tuple[float, float, float]
    nose_root_m: tuple[float, float, float]
    nose_tip_m: tuple[float, float, float]
    nose_radii_m: tuple[float, float]
    brow_m: float
    eye_depth_m: float
    cheek_m: float
    ear_radius_m: float
    ear_tilt_rad: float
    hair: str
    hair_m: float
    hair_dropout: float
    beard_m: float
    glasses: bool
    cap: bool
    neck_radius_m: float
    asym: float


def heldout_heads(n: int, seed: int) -> list[HeldoutHead]:
    """``n`` heads drawn from ``seed`` (distributions of this module alone)."""
    rng = np.random.default_rng([int(seed), 77])
    out = []
    for _ in range(n):
        u = rng.uniform
        ca = (u(0.092, 0.108), u(0.068, 0.082), u(0.088, 0.104))
        face_x = u(0.028, 0.045)
        fa = (u(0.055, 0.07), u(0.05, 0.062), u(0.05, 0.066))
        nose_len = u(0.018, 0.034)
        root = (ca[0] * u(0.78, 0.9), 0.0, u(-0.005, 0.012))
        tip = (root[0] + nose_len, 0.0, root[2] - u(0.03, 0.046))
        hair = HAIR_STYLES[int(rng.choice(4, p=[0.2, 0.35, 0.3, 0.15]))]
        out.append(HeldoutHead(
            scale=u(0.88, 1.12), cranium_axes_m=ca, cranium_exp=u(2.1, 3.0),
            face_axes_m=fa, face_centre_m=(face_x, 0.0, u(-0.055, -0.035)),
            face_exp=u(2.0, 2.6),
            jaw_axes_m=(u(0.035, 0.05), u(0.038, 0.055), u(0.025, 0.035)),
            nose_root_m=root, nose_tip_m=tip, nose_radii_m=(u(0.006, 0.009), u(0.009, 0.015)),
            brow_m=u(0.004, 0.012), eye_depth_m=u(0.006, 0.014), cheek_m=u(0.012, 0.02),
            ear_radius_m=u(0.024, 0.034), ear_tilt_rad=u(-0.3, 0.2),
            hair=hair, hair_m=u(0.006, 0.03), hair_dropout=u(0.0, 0.5),
            beard_m=u(0.006, 0.018) if rng.random() < 0.25 else 0.0,
            glasses=bool(rng.random() < 0.25), cap=bool(rng.random() < 0.15),
            neck_radius_m=u(0.045, 0.06), asym=u(-0.006, 0.006)))
    return out


# --- distance-field pieces (points (N, 3) in the head frame) ----------------------------------

def _superellipsoid(q: F64, c, axes, e: float) -> F64:
    """A lower bound of the distance to ``Σ|(q − c)/a|^e = 1`` (exact along the shortest axis)."""
    a = np.asarray(axes)
    g = (np.abs((q - np.asarray(c)) / a) ** e).sum(1) ** (1.0 / e)
    return (g - 1.0) * float(a.min())


def _capsule(q: F64, a, b, r: float) -> F64:
    a, b = np.asarray(a, float), np.asarray(b, float)
    ab = b - a
    h = np.clip(((q - a) @ ab) / float(ab @ ab), 0.0, 1.0)
    return np.linalg.norm(q - a - h[:, None] * ab, axis=1) - r


def _round_cone(q: F64, a, b, ra: float, rb: float) -> F64:
    """Distance to the cone-capped capsule with radius ``ra`` at ``a``, ``rb`` at ``b``
    (linearly in between; a close bound for small radius differences)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    ab = b - a
    h = np.clip(((q - a) @ ab) / float(ab @ ab), 0.0, 1.0)
    return np.linalg.norm(q - a - h[:, None] * ab, axis=1) - (ra + (rb - ra) * h)


def _torus_x(q: F64, c, R: float, r: float) -> F64:
    """A ring of radius ``R`` in the plane x = c_x around ``c``, tube radius ``r``."""
    p = q - np.asarray(c)
    ring = np.hypot(p[:, 1], p[:, 2]) - R
    return np.hypot(ring, p[:, 0]) - r


def _smin(a: F64, b: F64, k: float) -> F64:
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return b + (a - b) * h - k * h * (1.0 - h)


def _smax(a: F64, b: F64, k: float) -> F64:
    return -_smin(-a, -b, k)


def head_field(h: HeldoutHead, q: F64, neck_end_m: F64 | None = None) -> tuple[F64, F64]:
    """Signed distance [m] (a lower bound, negative inside) of head-frame points ``q`` (N, 3) to
    the head (and its neck down to ``neck_end_m``, head frame), and each point's dark-hair
    drop-out probability (that of the nearest part)."""
    s = h.scale
    q = np.asarray(q, float) / s
    x = q[:, 0]
    ca = h.cranium_axes_m
    d = _superellipsoid(q, (0.0, 0.0, 0.0), ca, h.cranium_exp)
    d = _smin(d, _superellipsoid(q, h.face_centre_m, h.face_axes_m, h.face_exp), 0.025)
    jaw_c = (h.face_centre_m[0] + 0.02, 0.0, h.face_centre_m[2] - 0.035)
    d = _smin(d, _superellipsoid(q, jaw_c, h.jaw_axes_m, 2.2), 0.02)
    # cheekbones, brow ridge, nose, lips
    for side in (-1.0, 1.0):
        d = _smin(d, np.linalg.norm(q - (h.nose_root_m[0] - 0.025, side * (0.04 + h.asym * side),
                                         h.nose_root_m[2] - 0.025), axis=1) - h.cheek_m, 0.015)
    brow_x = h.nose_root_m[0] + h.brow_m * 0.5
    d = _smin(d, _capsule(q, (brow_x - 0.01, -0.04, h.nose_root_m[2] + 0.018),
                          (brow_x - 0.01, 0.04, h.nose_root_m[2] + 0.018), 0.011), 0.012)
    d = _smin(d, _round_cone(q, h.nose_root_m, h.nose_tip_m, *h.nose_radii_m), 0.008)
    lip_z = h.nose_tip_m[2] - 0.022
    lip_x = h.face_centre_m[0] + h.face_axes_m[0] * 0.85
    d = _smin(d, _capsule(q, (lip_x, -0.022, lip_z), (lip_x, 0.022, lip_z), 0.009), 0.01)
    # eye sockets
    for side in (-1.0, 1.0):
        eye = (h.nose_root_m[0] + 0.004 + h.eye_depth_m, side * 0.033, h.nose_root_m[2] + 0.002)
        d = _smax(d, -(np.linalg.norm(q - eye, axis=1) - 0.02), 0.008)
    # ears: discs on the cranium's sides
    ct, st = np.cos(h.ear_tilt_rad), np.sin(h.ear_tilt_rad)
    for side in (-1.0, 1.0):
        c = np.array([-0.008, side * (ca[1] + 0.004), -0.01 + h.asym])
        p = q - c
        pr = np.stack([ct * p[:, 0] - st * p[:, 2], p[:, 1], st * p[:, 0] + ct * p[:, 2]], 1)
        r = h.ear_radius_m
        d = _smin(d, _superellipsoid(pr, (0.0, 0.0, 0.0), (r * 0.62, 0.009, r), 2.0), 0.006)
    # neck
    top = np.array([-0.025, 0.0, -0.07])
    bottom = top + (0.0, 0.0, -0.14) if neck_end_m is None else np.asarray(neck_end_m) / s
    d = _smin(d, _capsule(q, top, bottom, h.neck_radius_m), 0.03)
    drop = np.zeros(len(q))
    # hair and beard: layers over the skin, dark ones drop returns
    if h.hair != "none":
        shell = _superellipsoid(q, (0.0, 0.0, 0.0), ca, h.cranium_exp) - h.hair_m
        # not over the face: behind the hairline, above the ears
        cut = np.maximum(x - (ca[0] * 0.55 - 0.4 * q[:, 2]), -(q[:, 2] + 0.01 - 0.3 * x))
        if h.hair == "long":
            cut = np.minimum(cut, np.maximum(x + 0.01, -(q[:, 2] + 0.12)))
            shell = _smin(shell, _superellipsoid(q, (-0.05, 0.0, -0.06),
                                                 (0.05, ca[1] + 0.01, 0.09), 2.5), 0.02)
        if h.hair == "volume":
            shell = _smin(shell, _superellipsoid(q, (-0.01, 0.0, 0.03), (ca[0] + h.hair_m,
                                                 ca[1] + h.hair_m, ca[2] * 0.85 + h.hair_m),
                                                 2.2), 0.02)
        hair = np.maximum(shell, cut)
        drop = np.where(hair < d, h.hair_dropout, drop)
        d = np.minimum(d, hair)
    if h.beard_m > 0:
        jaw = _superellipsoid(q, jaw_c, np.asarray(h.jaw_axes_m) + h.beard_m, 2.2)
        beard = np.maximum(jaw, q[:, 2] - (lip_z - 0.008))
        drop = np.where(beard < d, 0.3, drop)
        d = _smin(d, beard, 0.006)
    if h.glasses:
        gx = h.nose_root_m[0] + 0.022
        gz = h.nose_root_m[2] + 0.002
        g = np.minimum(_torus_x(q, (gx, 0.033, gz), 0.021, 0.0025),
                       _torus_x(q, (gx, -0.033, gz), 0.021, 0.0025))
        g = np.minimum(g, _capsule(q, (gx, -0.012, gz + 0.004), (gx, 0.012, gz + 0.004), 0.002))
        for side in (-1.0, 1.0):
            g = np.minimum(g, _capsule(q, (gx, side * 0.054, gz), (-0.01, side * (ca[1] + 0.006),
                                                                   gz), 0.002))
        d = np.minimum(d, g)
    if h.cap:
        crown = _superellipsoid(q, (0.0, 0.0, 0.0), ca, h.cranium_exp) - 0.012
        capd = np.maximum(crown, -(q[:, 2] - 0.025 - 0.2 * x))
        brim = _superellipsoid(q, (ca[0] + 0.02, 0.0, 0.035 + 0.2 * ca[0]), (0.055, 0.075, 0.004),
                               2.5)
        capd = np.minimum(capd, brim)
        drop = np.where(capd < d, 0.0, drop)
        d = np.minimum(d, capd)
    return d * s, drop


# --- rendering ---------------------------------------------------------------------------------

def _rays(camera: PinholeCamera, box: tuple[int, int, int, int]) -> tuple[NDArray, F64]:
    """Flat pixel indices and ray directions ``(x, y, 1)`` (z-depth parameter) over ``box``."""
    r0, r1, c0, c1 = box
    v, u = np.mgrid[r0:r1, c0:c1]
    v, u = v.ravel(), u.ravel()
    d = np.stack([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones(u.size)], 1)
    return v * camera.width + u, d


def _box(camera: PinholeCamera, c: F64, r: float) -> tuple[int, int, int, int] | None:
    """Pixel box around the projection of a sphere (centre ``c``, radius ``r``)."""
    z = max(float(c[2]) - r, 0.05)
    if c[2] + r <= 0.05:
        return None
    W, H = camera.size_px()
    u0 = int(np.floor(camera.cx + camera.fx * (c[0] - r) / z)) - 1
    u1 = int(np.ceil(camera.cx + camera.fx * (c[0] + r) / z)) + 2
    v0 = int(np.floor(camera.cy + camera.fy * (c[1] - r) / z)) - 1
    v1 = int(np.ceil(camera.cy + camera.fy * (c[1] + r) / z)) + 2
    u0, u1, v0, v1 = max(u0, 0), min(u1, W), max(v0, 0), min(v1, H)
    return None if u0 >= u1 or v0 >= v1 else (v0, v1, u0, u1)


def sphere_trace(field, o: F64, d: F64, t0: F64, t1: F64, iterations: int = 40,
                 eps_m: float = 4e-4, leave_m: float = 0.015) -> F64:
    """Ray parameters of the first zero of ``field`` (points (N, 3) → distances (N,), a lower
    bound) along ``o + t·d`` (``o`` (3,) one origin) for ``t`` in ``[t0, t1]`` (inf where
    none). A ray whose distance grows again while more than ``leave_m`` from every surface has
    passed the object and misses."""
    t = t0.copy()
    nd = np.linalg.norm(d, axis=1)
    live = np.flatnonzero(t < t1)
    hit = np.full(len(t), np.inf)
    prev = np.full(len(t), np.inf)
    for _ in range(iterations):
        if live.size == 0:
            break
        dist = field(o + t[live, None] * d[live])
        done = dist < eps_m
        hit[live[done]] = t[live[done]]
        leaving = (dist > prev[live]) & (dist > leave_m)
        prev[live] = dist
        t[live] += np.maximum(dist, eps_m * 0.5) / nd[live]
        live = live[~done & ~leaving & (t[live] < t1[live])]
    return hit


def _sphere_span(o: F64, d: F64, r: float) -> tuple[F64, F64]:
    """Entry and exit parameters of rays ``o + t·d`` through the sphere |p| = r (inf: miss)."""
    a = (d * d).sum(1)
    b = d @ o if o.ndim == 1 else (o * d).sum(1)
    c = float(o @ o) - r * r if o.ndim == 1 else (o * o).sum(1) - r * r
    disc = b * b - a * c
    ok = disc > 0
    s = np.sqrt(np.where(ok, disc, 0.0))
    t0 = np.where(ok, (-b - s) / a, np.inf)
    t1 = np.where(ok, (-b + s) / a, -np.inf)
    return np.maximum(t0, 0.05), t1


def _ellipsoid_hit(o: F64, d: F64, axes: F64) -> tuple[F64, F64]:
    """Entry parameter of rays through the ellipsoid |p/a| = 1 (local frame), and the cosine of
    incidence there."""
    oa, da = o / axes, d / axes
    a = (da * da).sum(1)
    b = (oa * da).sum(1)
    c = (oa * oa).sum(1) - 1.0
    disc = b * b - a * c
    ok = disc > 0
    t = np.where(ok, (-b - np.sqrt(np.where(ok, disc, 0.0))) / a, np.inf)
    t = np.where(t > 0.05, t, np.inf)
    p = o + np.where(np.isfinite(t), t, 0.0)[:, None] * d
    n = p / axes ** 2
    cos = np.abs((n * d).sum(1)) / np.maximum(np.linalg.norm(n, axis=1)
                                               * np.linalg.norm(d, axis=1), 1e-12)
    return t, cos


def _trace_box(field, camera: PinholeCamera, box: tuple[int, int, int, int], c: F64, R: F64,
               span) -> tuple[NDArray[np.intp], F64, F64, F64]:
    """Hits of ``field`` (in the frame at ``c`` turned ``R``) over the box's pixels: flat pixel
    indices, depths, local points and local ray directions. Rays are traced on every second
    pixel each way first; the others start from their coarse neighbours' depth (those without
    a hit among them are left out) and from ``span``'s entry when they start inside."""
    r0, r1, c0, c1 = box
    h, w = r1 - r0, c1 - c0
    idx, d = _rays(camera, box)
    o = -c @ R
    dl = d @ R
    t0, t1 = span(o, dl)
    coarse = np.zeros((h, w), bool)
    coarse[::2, ::2] = True
    t = np.full(h * w, np.inf)
    ci = np.flatnonzero(coarse.ravel() & (t0 < t1))
    t[ci] = sphere_trace(field, o, dl[ci], t0[ci], t1[ci])
    tc = t.reshape(h, w)[::2, ::2]
    i0, j0 = np.arange(h) // 2, np.arange(w) // 2
    i1 = np.minimum(i0 + np.arange(h) % 2, tc.shape[0] - 1)
    j1 = np.minimum(j0 + np.arange(w) % 2, tc.shape[1] - 1)
    near = np.minimum.reduce([tc[i0][:, j0], tc[i1][:, j0], tc[i0][:, j1],
                              tc[i1][:, j1]]).ravel()
    fi = np.flatnonzero(~coarse.ravel() & np.isfinite(near) & (t0 < t1))
    start = np.maximum(near[fi] - 0.025, t0[fi])
    inside = field(o + start[:, None] * dl[fi]) < 0
    start[inside] = t0[fi][inside]
    t[fi] = sphere_trace(field, o, dl[fi], start, t1[fi], iterations=24)
    hit = np.flatnonzero(np.isfinite(t))
    return idx[hit], t[hit], o + t[hit, None] * dl[hit], dl[hit]


@dataclass(frozen=True, eq=False)
class HeldoutFrame:
    """One rendered frame: depth [m] (NaN = no return), the camera, the true ``T_cam_head`` (7,)
    of this family's head frame (``None``: no person), the head's index and its head mask."""

    index: int
    depth_m: NDArray[np.float32]
    intrinsics: PinholeCamera
    T_cam_head: F64 | None
    head: int
    head_mask: NDArray[np.bool_]


def render_heldout(camera: PinholeCamera, head: HeldoutHead | None, T_cam_head: F64,
                   rng: np.random.Generator, *, body_yaw_rad: float = 0.0,
                   wall: tuple[F64, float] | None = None, noise: bool = True,
                   extra: tuple[F64, F64, F64, float] | None = None
                   ) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """Depth [m] of ``head`` at ``T_cam_head`` with its neck and torso (turned ``body_yaw_rad``
    from facing the camera), a ``wall`` ``(n, o)``: the plane n·p = o, and an ``extra`` object
    (centre, axes, R, exponent: a superellipsoid); Kinect v1 noise unless ``noise`` is off.
    Returns the depth and the mask of pixels that saw the head."""
    W, H = camera.size_px()
    z = np.full(H * W, np.inf, np.float32)
    cos = np.ones(H * W, np.float32)
    drop = np.zeros(H * W, np.float32)
    head_pix = np.zeros(H * W, bool)
    if head is not None:
        c = np.asarray(T_cam_head[:3], float)
        R = quat_to_matrix(np.asarray(T_cam_head[3:], float))
        R_body = R_FRONTAL @ np.array([[np.cos(body_yaw_rad), -np.sin(body_yaw_rad), 0.0],
                                       [np.sin(body_yaw_rad), np.cos(body_yaw_rad), 0.0],
                                       [0.0, 0.0, 1.0]])
        neck_base = c + R_body @ (np.array([-0.03, 0.0, -0.19]) * head.scale)
        neck_h = R.T @ (neck_base - c)
        torso_c = neck_base + R_body @ np.array([-0.01, 0.0, -0.22])
        # torso, analytic
        box = _box(camera, torso_c, 0.32)
        if box is not None:
            idx, d = _rays(camera, box)
            t, cs = _ellipsoid_hit((-torso_c @ R_body)[None].repeat(len(d), 0), d @ R_body,
                                   np.array([0.11, 0.2, 0.25]))
            near = t < z[idx]
            z[idx[near]], cos[idx[near]] = t[near], cs[near]
        r_b = 0.24 * head.scale
        box = _box(camera, c, r_b)
        if box is not None:
            # start at the nearer of two spheres that hold the head and the neck
            top = np.array([-0.025, 0.0, -0.07]) * head.scale
            mid = 0.5 * (top + neck_h)
            r_head = (0.19 if head.cap else 0.16) * head.scale
            r_neck = 0.5 * float(np.linalg.norm(neck_h - top)) + 0.09 * head.scale

            def span(o: F64, dl: F64) -> tuple[F64, F64]:
                a0, a1 = _sphere_span(o, dl, r_head)
                b0, b1 = _sphere_span(o - mid, dl, r_neck)
                return np.minimum(a0, b0), np.maximum(a1, b1)

            def field(q: F64) -> F64:
                return head_field(head, q, neck_h)[0]

            idx, th, qh, dh = _trace_box(field, camera, box, c, R, span)
            hit = th < z[idx]
            idx, th, qh, dh = idx[hit], th[hit], qh[hit], dh[hit]
            if idx.size:
                e = 3e-4
                grad = np.stack([field(qh + e * ax) - field(qh - e * ax)
                                 for ax in np.eye(3)], 1)
                dn = dh / np.linalg.norm(dh, axis=1)[:, None]
                cs = np.abs((grad * dn).sum(1)) / np.maximum(np.linalg.norm(grad, axis=1), 1e-12)
                k = idx
                z[k], cos[k] = th, cs
                drop[k] = head_field(head, qh, neck_h)[1]
                head_pix[k] = (qh[:, 2] > -0.09 * head.scale) | (qh[:, 0] > 0.0)
    if extra is not None:
        ec, axes, Re, ex = extra
        rad = float(np.max(axes)) * 1.8
        box = _box(camera, ec, rad)
        if box is not None:
            def obj(q: F64) -> F64:
                return _superellipsoid(q, (0.0, 0.0, 0.0), axes, ex)

            idx, te, q, dl = _trace_box(obj, camera, box, ec, Re,
                                        lambda o, dl: _sphere_span(o, dl, rad))
            hit = te < z[idx]
            idx, te, q, dl = idx[hit], te[hit], q[hit], dl[hit]
            if idx.size:
                e = 3e-4
                grad = np.stack([obj(q + e * ax) - obj(q - e * ax) for ax in np.eye(3)], 1)
                dn = dl / np.linalg.norm(dl, axis=1)[:, None]
                k = idx
                z[k] = te
                cos[k] = np.abs((grad * dn).sum(1)) / np.maximum(np.linalg.norm(grad, axis=1),
                                                                 1e-12)
                head_pix[k] = False
    if wall is not None:
        n, off = wall
        _, d = _rays(camera, (0, H, 0, W))
        nd = d @ n
        t = np.where(nd > 1e-6, off / np.where(nd > 1e-6, nd, 1.0), np.inf)
        near = t < z
        z[near] = t[near]
        cos[near] = (nd / np.linalg.norm(d, axis=1))[near]
        drop[near] = 0.0
        head_pix[near] = False
    zi = z.reshape(H, W)
    mask = head_pix.reshape(H, W)
    if not noise:
        return np.where(np.isfinite(zi), zi, np.float32(np.nan)).astype(np.float32), mask
    depth, _ = apply_kinect_noise(camera, zi, cos.reshape(H, W),
                                  drop.reshape(H, W) if drop.any() else None, rng)
    return depth, mask


def _pose(rng: np.random.Generator, camera: PinholeCamera, z_range_m: tuple[float, float],
          angles_deg: tuple[float, float, float]) -> F64:
    W, H = camera.size_px()
    z = rng.uniform(*z_range_m)
    u, v = rng.uniform(0.2, 0.8) * W, rng.uniform(0.22, 0.7) * H
    c = np.array([(u - camera.cx) / camera.fx * z, (v - camera.cy) / camera.fy * z, z])
    y, p, r = np.radians(angles_deg) * rng.uniform(-1.0, 1.0, 3)
    return np.concatenate([c, matrix_to_quat(matrix_from_ypr(y, p, r))])


def _wall_behind(rng: np.random.Generator, z_m: float) -> tuple[F64, float] | None:
    if rng.random() < 0.2:
        return None
    n = np.array([rng.normal(0, 0.15), rng.normal(0, 0.15), 1.0])
    n /= np.linalg.norm(n)
    return n, float((z_m + rng.uniform(0.4, 1.6)) * n[2])


def heldout_frames(n_frames: int, seed: int, n_heads: int = 50, *, width: int = 640,
                   height: int = 480, empty: int = 0,
                   z_range_m: tuple[float, float] = (0.7, 1.3),
                   angles_deg: tuple[float, float, float] = (75.0, 60.0, 30.0),
                   noise: bool = True) -> Iterator[HeldoutFrame]:
    """``n_frames`` frames of ``n_heads`` heads of this family (frame ``i`` shows head
    ``i mod n_heads``), yaw / pitch / roll uniform within ± ``angles_deg``, head centre
    ``z_range_m`` away; then ``empty`` frames without a person (a wall and an object)."""
    camera = kinect_depth_camera(width, height)
    heads = heldout_heads(n_heads, seed)
    for i in range(n_frames + empty):
        rng = np.random.default_rng([int(seed), 5, i])
        if i < n_frames:
            T = _pose(rng, camera, z_range_m, angles_deg)
            yaw = float(ypr_from_matrix(quat_to_matrix(T[3:]))[0])
            depth, mask = render_heldout(camera, heads[i % n_heads], T, rng,
                                         body_yaw_rad=0.3 * yaw + rng.normal(0, 0.1),
                                         wall=_wall_behind(rng, float(T[2])), noise=noise)
            yield HeldoutFrame(i, depth, camera, T, i % n_heads, mask)
        else:
            zc = rng.uniform(0.8, 2.0)
            ec = np.array([rng.uniform(-0.3, 0.3) * zc, rng.uniform(-0.2, 0.2) * zc, zc])
            axes = rng.uniform(0.05, 0.2, 3)
            extra = (ec, axes, matrix_from_ypr(*rng.uniform(-1.5, 1.5, 3)), rng.uniform(2.0, 4.0))
            depth, mask = render_heldout(camera, None, np.zeros(7), rng,
                                         wall=_wall_behind(rng, zc), extra=extra, noise=noise)
            yield HeldoutFrame(i, depth, camera, None, -1, mask)
