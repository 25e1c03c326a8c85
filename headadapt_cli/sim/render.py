"""Vectorised ray casting of the person model into Kinect v1 depth, RGB and part labels.

Rays leave the camera centre with directions ``(x, y, 1)`` (x, y the normalised image
coordinates), so a ray's parameter is the z-depth. Every primitive is cast only over the pixels of
its projected bounding box (exact for ellipsoids and spheres via the dual quadric); a z-buffer
keeps the nearest hit and its primitive, and the cosine of the incidence angle (for the noise
model and the shading) is then evaluated only at each primitive's visible pixels. Ellipsoids,
spheres and the cylinder of a capsule are quadrics ``(p − c)ᵀM(p − c) = 1`` whose ray
coefficients are separable in x and y, which keeps each primitive to a few array operations per
pixel.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from headadapt_cli.camera import PinholeCamera
from headadapt_cli.geometry import quat_rotate
from headadapt_cli.sim.kinect import (
    F32,
    KinectNoise,
    RayGrid,
    apply_kinect_noise,
    ray_grid,
    standard_normal_f32,
)
from headadapt_cli.sim.person import (
    LABEL_HEAD,
    Box,
    Capsule,
    Ellipsoid,
    Plane,
    Primitive,
    Scene,
    scene_primitives,
)

NEAR_M = 0.01
DEFAULT_NOISE = KinectNoise()
_Bbox = tuple[int, int, int, int]  # r0, r1, c0, c1


@dataclass(frozen=True, eq=False)
class RenderedFrame:
    """One depth frame of the depth camera.

    ``depth_m`` (H, W) float32 [m], NaN = no return; ``label`` (H, W) uint8: the part hit by
    the pixel's ray (after lateral jitter, whether or not its return survived; 0 none, 1 head,
    2 body/neck, 3 chair/wall, 4 occluder); ``T_cam_head`` (7,); ``depth_exact_m`` (H, W) the
    noise-free geometry (NaN where the ray hits nothing).
    """

    depth_m: F32
    label: NDArray[np.uint8]
    T_cam_head: NDArray[np.float64]
    depth_exact_m: F32


# --- bounding boxes ------------------------------------------------------------------------------

def _bbox_from_dual(camera: PinholeCamera, E: NDArray, cz: float) -> _Bbox | None:
    """Pixel box of a quadric with dual ``E = R S² Rᵀ − c cᵀ`` (ellipsoid); None if behind."""
    W, H = camera.size_px()
    if E[2, 2] >= 0.0:                       # straddles the camera plane
        return (0, H, 0, W)
    if cz <= 0.0:
        return None
    out = []
    for i, (f, c0, n) in enumerate(((camera.fx, camera.cx, W), (camera.fy, camera.cy, H))):
        disc = np.sqrt(max(E[i, 2] ** 2 - E[i, i] * E[2, 2], 0.0))
        s1, s2 = (E[i, 2] + disc) / E[2, 2], (E[i, 2] - disc) / E[2, 2]
        lo = int(np.floor(f * min(s1, s2) + c0))
        hi = int(np.ceil(f * max(s1, s2) + c0)) + 1
        out.append((max(lo, 0), min(hi, n)))
    (c0_, c1_), (r0, r1) = out
    if r0 >= r1 or c0_ >= c1_:
        return None
    return (r0, r1, c0_, c1_)


def _ellipsoid_dual(centre: NDArray, axes: NDArray, R: NDArray) -> NDArray:
    return (R * axes ** 2) @ R.T - np.outer(centre, centre)


def _union(a: _Bbox | None, b: _Bbox | None) -> _Bbox | None:
    if a is None or b is None:
        return a if b is None else b
    return (min(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), max(a[3], b[3]))


def _bbox(camera: PinholeCamera, p: Primitive) -> _Bbox | None:
    W, H = camera.size_px()
    if isinstance(p, Ellipsoid):
        return _bbox_from_dual(camera, _ellipsoid_dual(p.centre_m, p.axes_m, p.R), p.centre_m[2])
    if isinstance(p, Capsule):
        r2 = np.full(3, p.radius_m)
        return _union(_bbox_from_dual(camera, _ellipsoid_dual(p.p0_m, r2, np.eye(3)), p.p0_m[2]),
                      _bbox_from_dual(camera, _ellipsoid_dual(p.p1_m, r2, np.eye(3)), p.p1_m[2]))
    if isinstance(p, Box):
        signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
        corners = p.centre_m + (signs * p.half_m) @ p.R.T
        if np.all(corners[:, 2] <= NEAR_M):
            return None
        if np.any(corners[:, 2] <= NEAR_M):
            return (0, H, 0, W)
        uv = camera.project(corners)
        c0 = max(int(np.floor(uv[:, 0].min())), 0)
        c1 = min(int(np.ceil(uv[:, 0].max())) + 1, W)
        r0 = max(int(np.floor(uv[:, 1].min())), 0)
        r1 = min(int(np.ceil(uv[:, 1].max())) + 1, H)
        return None if (r0 >= r1 or c0 >= c1) else (r0, r1, c0, c1)
    return (0, H, 0, W)


# --- intersections over a pixel box ------------------------------------------------------------

def _lin(g: RayGrid, box: _Bbox, v: NDArray) -> F32:
    """``v · (x, y, 1)`` over the box, (h, w) float32."""
    r0, r1, c0, c1 = box
    return (float(v[0]) * g.xs[c0:c1])[None, :] + (float(v[1]) * g.ys[r0:r1]
                                                    + np.float32(v[2]))[:, None]


def _quadric(g: RayGrid, box: _Bbox, M: NDArray, c: NDArray,
             want_exit: bool = False) -> tuple[F32, F32 | None]:
    """Entry depth (inf = miss) and (if ``want_exit``) exit depth of the quadric
    ``(p − c)ᵀM(p − c) = 1`` over the box.

    For accuracy in float32 the ray parameter is solved relative to the centre's depth ``c_z``:
    ``t = c_z + τ`` with ``e = c_z·d − c = (c_z x − c_x, c_z y − c_y, 0)`` small, so that
    ``a τ² + 2 b τ + k = 0`` with ``a = dᵀMd``, ``b = dᵀMe``, ``k = eᵀMe − 1`` has no large
    cancellations. Each coefficient is a sum of per-column, per-row and ``x·y`` terms.
    """
    r0, r1, c0, c1 = box
    xs = g.xs[c0:c1].astype(np.float64)
    ys = g.ys[r0:r1].astype(np.float64)
    tc = float(c[2])
    e0, e1 = tc * xs - c[0], tc * ys - c[1]               # e along columns and rows
    M00, M01, M02, M11, M12, M22 = (float(M[0, 0]), float(M[0, 1]), float(M[0, 2]),
                                    float(M[1, 1]), float(M[1, 2]), float(M[2, 2]))
    f32 = np.float32
    a = ((M00 * xs + 2 * M02) * xs).astype(f32)[None, :] + (
        (M11 * ys + 2 * M12) * ys + M22).astype(f32)[:, None]
    b = ((M00 * xs + M02) * e0).astype(f32)[None, :] + ((M11 * ys + M12) * e1).astype(f32)[:, None]
    k = (M00 * e0 * e0).astype(f32)[None, :] + (M11 * e1 * e1 - 1.0).astype(f32)[:, None]
    if M01 != 0.0:
        xy = g.xy[r0:r1, c0:c1]
        a += f32(2 * M01) * xy
        # x·e1 + y·e0 = 2 c_z xy − c_y x − c_x y
        # 2 e0 e1 = 2 (c_z² xy − c_z c_y x − c_z c_x y + c_x c_y)
        b += (f32(2 * M01 * tc) * xy + (-M01 * c[1] * xs).astype(f32)[None, :]
              + (-M01 * c[0] * ys).astype(f32)[:, None])
        k += (f32(2 * M01 * tc * tc) * xy + (-2 * M01 * tc * c[1] * xs).astype(f32)[None, :]
              + (2 * M01 * (c[0] * c[1] - tc * c[0] * ys)).astype(f32)[:, None])
    disc = b * b
    k *= a
    disc -= k
    hit = disc > 0.0
    np.maximum(disc, 0.0, out=disc)
    s = np.sqrt(disc, out=disc)
    with np.errstate(divide="ignore", invalid="ignore"):
        np.divide(1.0, a, out=a)                          # a now holds 1/a
        t_exit = (s - b) * a + f32(tc) if want_exit else None
        b += s
        b *= a
        t = np.subtract(f32(tc), b, out=b)                # c_z + (−b − s)/a
    hit &= t > NEAR_M
    np.copyto(t, f32(np.inf), where=~hit)
    return t, t_exit


def _cast_ellipsoid(g: RayGrid, box: _Bbox, e: Ellipsoid) -> F32:
    """An ellipsoid, or the solid ``ellipsoid ∩ {n·p ≤ o}`` when ``e.keep`` is set."""
    M = (e.R / e.axes_m ** 2) @ e.R.T
    if e.keep is None:
        return _quadric(g, box, M, e.centre_m)[0]
    t_in, t_out = _quadric(g, box, M, e.centre_m, want_exit=True)
    assert t_out is not None  # want_exit=True
    n, o = e.keep
    nd = _lin(g, box, n)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_plane = np.float32(o) / nd
        # the ray is inside the half-space for t ≤ t_plane (nd > 0) or t ≥ t_plane (nd < 0)
        on_cut = (nd < 0.0) & (t_plane > t_in)
        t = np.where(on_cut, t_plane, t_in)
        t_end = np.where(nd > 0.0, np.minimum(t_out, t_plane), t_out)
        ok = np.isfinite(t_in) & (t <= t_end) & ((nd != 0.0) | (o >= 0.0))
    return np.where(ok, t, np.float32(np.inf))


def _cast_capsule(g: RayGrid, box: _Bbox, cap: Capsule) -> F32:
    axis = cap.p1_m - cap.p0_m
    L = float(np.linalg.norm(axis))
    w = axis / L
    r2 = cap.radius_m ** 2
    t, _ = _quadric(g, box, (np.eye(3) - np.outer(w, w)) / r2, cap.p0_m)
    with np.errstate(invalid="ignore"):
        h = t * _lin(g, box, w) - float(w @ cap.p0_m)
    finite = np.isfinite(t)
    sphere_M = np.eye(3) / r2
    for end, cut in ((cap.p0_m, finite & (h < 0.0)), (cap.p1_m, finite & (h > L))):
        if cut.any():
            np.copyto(t, _quadric(g, box, sphere_M, end)[0], where=cut)
    return t


def _cast_box(g: RayGrid, box: _Bbox, bx: Box) -> F32:
    Rt = bx.R.T
    o = -Rt @ bx.centre_m
    tnear: F32 | None = None
    tfar: F32 | None = None
    with np.errstate(divide="ignore", invalid="ignore"):
        for i in range(3):
            inv = 1.0 / _lin(g, box, Rt[i])
            t1 = (float(-bx.half_m[i] - o[i])) * inv
            t2 = (float(bx.half_m[i] - o[i])) * inv
            tn, tf = np.minimum(t1, t2), np.maximum(t1, t2)
            if tnear is None or tfar is None:
                tnear, tfar = tn, tf
            else:
                np.maximum(tnear, tn, out=tnear)
                np.minimum(tfar, tf, out=tfar)
        assert tnear is not None and tfar is not None  # set by the first axis
        hit = (tnear <= tfar) & (tnear > NEAR_M)
    np.copyto(tnear, np.float32(np.inf), where=~hit)
    return tnear


def _cast_plane(g: RayGrid, box: _Bbox, pl: Plane) -> F32:
    nd = _lin(g, box, pl.normal)
    r0, r1, c0, c1 = box
    corners = [float(pl.normal @ (x, y, 1.0)) for x in (g.xs[c0], g.xs[c1 - 1])
               for y in (g.ys[r0], g.ys[r1 - 1])]
    with np.errstate(divide="ignore"):
        t = np.divide(np.float32(pl.offset_m), nd, out=nd)
    if not (min(corners) > 1e-6 and pl.offset_m > NEAR_M * max(corners)):
        # some rays miss the plane (or meet it behind the camera)
        nd = _lin(g, box, pl.normal)
        np.copyto(t, np.float32(np.inf), where=~((nd > 1e-9) & (t > NEAR_M)))
    return t


#: The caster of each primitive type (each takes its own type as third argument).
_CASTERS: dict[type, Callable[[RayGrid, _Bbox, Any], F32]] = {
    Ellipsoid: _cast_ellipsoid, Capsule: _cast_capsule, Box: _cast_box, Plane: _cast_plane}


# --- incidence angles at the visible hits -----------------------------------------------------

def _cos_at(p: Primitive, x: F32, y: F32, t: F32) -> F32:
    """|cos| of the angle between the surface normal and the ray at hits ``t·(x, y, 1)`` (1-D)."""
    f32 = np.float32
    d = (x, y, np.ones_like(x))
    P = (t * x, t * y, t)
    inv_norm = 1.0 / np.sqrt(x * x + y * y + 1.0)

    def cos_of(n: tuple) -> F32:
        nn = np.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
        with np.errstate(invalid="ignore", divide="ignore"):
            c = np.abs(n[0] * d[0] + n[1] * d[1] + n[2] * d[2]) / nn * inv_norm
        return np.minimum(np.nan_to_num(c, nan=1.0), 1.0)

    if isinstance(p, Plane):
        return cos_of(tuple(f32(v) for v in p.normal))
    if isinstance(p, Box):
        e = [P[j] - f32(p.centre_m[j]) for j in range(3)]
        loc = [sum(f32(p.R[j, i]) * e[j] for j in range(3)) / f32(p.half_m[i]) for i in range(3)]
        # the face hit is the one whose axis the point reaches (|local/half| largest)
        Rn = p.R[:, np.argmax(np.abs(np.stack(loc)), axis=0)].astype(f32)
        return cos_of((Rn[0], Rn[1], Rn[2]))
    if isinstance(p, Capsule):
        axis = p.p1_m - p.p0_m
        L = float(np.linalg.norm(axis))
        w = axis / L
        e = [P[j] - f32(p.p0_m[j]) for j in range(3)]
        h = np.clip(e[0] * f32(w[0]) + e[1] * f32(w[1]) + e[2] * f32(w[2]), 0.0, L)
        return cos_of(tuple(e[j] - h * f32(w[j]) for j in range(3)))
    M = ((p.R / p.axes_m ** 2) @ p.R.T).astype(f32)
    e = [P[j] - f32(p.centre_m[j]) for j in range(3)]
    g = tuple(M[j, 0] * e[0] + M[j, 1] * e[1] + M[j, 2] * e[2] for j in range(3))
    c = cos_of(g)
    if p.keep is not None:
        n, o = p.keep
        f = g[0] * e[0] + g[1] * e[1] + g[2] * e[2]                 # 1 on the ellipsoid
        on_cut = (f < 0.999) & (np.abs(n[0] * P[0] + n[1] * P[1] + n[2] * P[2] - o) < 1e-3)
        if on_cut.any():
            c = np.where(on_cut, cos_of(tuple(f32(v) for v in n)), c)
    return c


def _plane_cos(g: RayGrid, box: _Bbox, pl: Plane) -> F32:
    """|n·d|/|d| of a plane over the box."""
    r0, r1, c0, c1 = box
    nd = _lin(g, box, pl.normal)
    nd /= g.norm[r0:r1, c0:c1]
    return np.abs(nd, out=nd)


def _incidence(camera: PinholeCamera, prims: list[Primitive], boxes: list[_Bbox | None],
               order: list[int], z: F32, pid: NDArray[np.uint8], first_covers: bool) -> F32:
    """(H, W) incidence cosines of the z-buffer's hits (0 where nothing was hit).

    Planes are evaluated densely over their box, everything else only at its visible pixels.
    ``first_covers``: the first primitive of ``order`` is a plane that every ray hits, so its
    cosines can start the image.
    """
    g = ray_grid(camera)
    W, _ = camera.size_px()
    cos: F32 | None = None
    for j in order:
        p, box, i = prims[j], boxes[j], j + 1
        if box is None:
            continue
        r0, r1, c0, c1 = box
        if cos is None:
            if first_covers:
                assert isinstance(p, Plane)  # first_covers: the first primitive is a plane
                cos = _plane_cos(g, box, p)
                continue
            cos = np.zeros(z.shape, np.float32)
        if isinstance(p, Plane) and (r1 - r0) * (c1 - c0) > 4096:
            np.copyto(cos[r0:r1, c0:c1], _plane_cos(g, box, p), where=pid[r0:r1, c0:c1] == i)
            continue
        rr, cc = np.nonzero(pid[r0:r1, c0:c1] == i)
        if rr.size == 0:
            continue
        rr += r0
        cc += c0
        flat = rr * W + cc
        cos.ravel()[flat] = _cos_at(p, g.xs[cc], g.ys[rr], z.ravel()[flat])
    return np.zeros(z.shape, np.float32) if cos is None else cos


def cast_primitives(camera: PinholeCamera, prims: list[Primitive], *, need_cos: bool = True,
                    cull: bool = True) -> tuple[F32, NDArray[np.uint8], F32 | None]:
    """Z-buffer of ``prims`` (camera frame): depth (H, W) float32 with inf for no surface,
    1-based primitive index (0 = none) and incidence cosine (None unless ``need_cos``).

    Planes are cast first (a wall covering the image then starts the z-buffer without
    comparisons). ``cull=False`` casts every primitive over the whole image (a reference for
    benchmarks).
    """
    if len(prims) > 255:
        raise ValueError(f"at most 255 primitives, not {len(prims)}")
    W, H = camera.size_px()
    g = ray_grid(camera)
    full = (0, H, 0, W)
    boxes: list[_Bbox | None] = [_bbox(camera, p) if cull else full for p in prims]
    order = sorted(range(len(prims)), key=lambda j: not isinstance(prims[j], Plane))
    z: F32 | None = None
    pid: NDArray[np.uint8] | None = None
    first_covers = False
    for j in order:
        box = boxes[j]
        if box is None:
            continue
        t = _CASTERS[type(prims[j])](g, box, prims[j])
        if z is None and box == full:
            hit = np.isfinite(t)
            first_covers = isinstance(prims[j], Plane) and bool(hit.all())
            z, pid = t, hit.view(np.uint8) * np.uint8(j + 1)
            continue
        if z is None or pid is None:
            z = np.full((H, W), np.inf, np.float32)
            pid = np.zeros((H, W), np.uint8)
        r0, r1, c0, c1 = box
        zb = z[r0:r1, c0:c1]
        win = t < zb
        np.copyto(zb, t, where=win)
        np.copyto(pid[r0:r1, c0:c1], np.uint8(j + 1), where=win)
    if z is None or pid is None:
        z = np.full((H, W), np.inf, np.float32)
        pid = np.zeros((H, W), np.uint8)
    cos = _incidence(camera, prims, boxes, order, z, pid, first_covers) if need_cos else None
    return z, pid, cos


# --- public rendering --------------------------------------------------------------------------

def render_depth(camera: PinholeCamera, scene: Scene, T_cam_head: ArrayLike, *,
                 rng: np.random.Generator | None = None, noise: bool = True,
                 kinect: KinectNoise = DEFAULT_NOISE) -> RenderedFrame:
    """Kinect v1 depth of ``scene`` with the head at ``T_cam_head`` (7,) in the camera frame.

    ``noise=False`` gives the exact geometry (NaN only where the ray hits nothing, no range
    limits). With noise, ``rng`` drives every random effect (``None`` means
    ``default_rng(0)``, so that unseeded calls are still reproducible).
    """
    T_cam_head = np.asarray(T_cam_head, dtype=float).copy()
    if T_cam_head.shape != (7,):
        raise ValueError(f"T_cam_head must have shape (7,), not {T_cam_head.shape}")
    prims = scene_primitives(scene, T_cam_head)
    z, pid, cos = cast_primitives(camera, prims, need_cos=noise)
    label_of = np.array([0] + [p.surface.label for p in prims], np.uint8)
    exact = np.where(np.isfinite(z), z, np.float32(np.nan))
    if not noise:
        return RenderedFrame(exact, np.take(label_of, pid), T_cam_head, exact.copy())
    rng = np.random.default_rng(0) if rng is None else rng
    drop_of = np.array([0.0] + [p.surface.dropout for p in prims], np.float32)
    hair = np.take(drop_of, pid) if drop_of.any() else None
    assert cos is not None  # need_cos=noise
    depth, src = apply_kinect_noise(camera, z, cos, hair, rng, kinect)
    if src is not None:
        pid = np.take(pid, src)
    return RenderedFrame(depth, np.take(label_of, pid), T_cam_head, exact)


def render_rgb(camera: PinholeCamera, scene: Scene, T_cam_head: ArrayLike, *,
               rng: np.random.Generator | None = None, noise: bool = False) -> NDArray[np.uint8]:
    """(H, W, 3) uint8 bgr8 image of the scene, shaded by a light at the camera.

    ``scene`` and ``T_cam_head`` must be expressed in this camera's frame (see
    :meth:`Scene.transformed` for the RGB camera of a Kinect). ``noise`` adds sensor noise
    (σ ≈ 2 grey levels) drawn from ``rng`` (``None`` means ``default_rng(0)``).
    """
    T_cam_head = np.asarray(T_cam_head, dtype=float)
    prims = scene_primitives(scene, T_cam_head)
    z, pid, cos = cast_primitives(camera, prims, need_cos=True)
    assert cos is not None  # need_cos=True
    colours = np.array([(0, 0, 0)] + [p.surface.bgr for p in prims], np.float32)
    shade = np.float32(0.3) + np.float32(0.7) * cos
    img = colours[pid] * shade[..., None]
    _paint_eyes(camera, scene, T_cam_head, z, pid, prims, img)
    if noise:
        rng = np.random.default_rng(0) if rng is None else rng
        img += np.float32(2.0) * standard_normal_f32(rng, img.shape)
    return np.clip(img + np.float32(0.5), 0, 255).astype(np.uint8)


def _paint_eyes(camera: PinholeCamera, scene: Scene, T_cam_head: NDArray, z: F32,
                pid: NDArray[np.uint8], prims: list[Primitive], img: F32) -> None:
    """Dark irises at the eyes, where the eye points are visible."""
    s = scene.subject
    if s is None:
        return
    head_ids = np.array([0] + [p.surface.label == LABEL_HEAD for p in prims], bool)
    r_m = 0.0065 * s.head_scale
    W, H = camera.size_px()
    for side in ("left", "right"):
        p = quat_rotate(T_cam_head[3:], s.eye_head_m(side)) + T_cam_head[:3]
        if p[2] <= NEAR_M:
            continue
        u, v = camera.project(p[None])[0]
        rad = camera.fx * r_m / p[2]
        r0, r1 = max(int(v - rad - 1), 0), min(int(v + rad + 2), H)
        c0, c1 = max(int(u - rad - 1), 0), min(int(u + rad + 2), W)
        if r0 >= r1 or c0 >= c1:
            continue
        vv, uu = np.mgrid[r0:r1, c0:c1]
        disk = ((uu - u) ** 2 + (vv - v) ** 2 <= rad * rad) & head_ids[pid[r0:r1, c0:c1]]
        disk &= np.abs(z[r0:r1, c0:c1] - p[2]) < 0.012
        img[r0:r1, c0:c1][disk] = (40.0, 45.0, 50.0)

