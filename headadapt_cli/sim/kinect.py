"""Kinect v1 cameras and depth-noise model (vectorised numpy).

Cameras: :class:`~headadapt_cli.camera.PinholeCamera` (optical frame z forward, x right,
y down, no distortion, pixel centres at integer coordinates) with the intrinsics of the
uncalibrated Kinect v1 at 640x480: depth ``fx = fy = 575.8`` px, RGB 525 px; other resolutions
scale them (:func:`kinect_depth_camera`, :func:`kinect_rgb_camera`).

Noise, applied by :func:`apply_kinect_noise` in this order: lateral jitter (each pixel reads the
surface of a neighbour offset by rounded normal steps of ``σ ≈ 0.8 + 0.035·θ/(π/2 − θ)`` px),
mixed ("flying") pixels and drop-outs on the far side of depth edges, the projector's shadow
(baseline 7.5 cm), grazing-angle and dark-hair drop-outs, axial noise, disparity quantisation,
then out-of-range returns and the invalid columns at one image edge.

Axial noise (Nguyen, Izadi & Lovell 2012) is the spread of the *delivered* depth, which is
quantised; the Gaussian added before quantisation therefore has the variance
``σz² − q²/12`` (``q`` the local quantisation step), so that the final spread matches σz.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from headadapt_cli.camera import PinholeCamera

F32 = NDArray[np.float32]

#: Disparity to depth of the Kinect v1: ``z = 1 / (DISP_A − DISP_B·d)`` [m] for 11-bit ``d``.
DISP_A = 3.3309495161
DISP_B = 0.0030711016
#: Reference intrinsics at 640x480 (depth and RGB cameras).
DEPTH_F_PX = 575.8
RGB_F_PX = 525.0
REF_WIDTH, REF_HEIGHT = 640, 480


def _kinect_camera(f_px: float, width: int, height: int) -> PinholeCamera:
    if width < 8 or height < 8:
        raise ValueError(f"image size {width}x{height} is too small (at least 8x8)")
    sx, sy = width / REF_WIDTH, height / REF_HEIGHT
    # (c + 0.5)·s − 0.5 keeps the principal point at the same place on the sensor.
    return PinholeCamera(f_px * sx, f_px * sy, (319.5 + 0.5) * sx - 0.5,
                         (239.5 + 0.5) * sy - 0.5, int(width), int(height))


def kinect_depth_camera(width: int = 640, height: int = 480) -> PinholeCamera:
    """The Kinect v1 depth (IR) camera, intrinsics scaled to ``width`` x ``height``."""
    return _kinect_camera(DEPTH_F_PX, width, height)


def kinect_rgb_camera(width: int = 640, height: int = 480) -> PinholeCamera:
    """The Kinect v1 RGB camera, intrinsics scaled to ``width`` x ``height``."""
    return _kinect_camera(RGB_F_PX, width, height)


@dataclass(frozen=True, eq=False)
class RayGrid:
    """Per-camera constants: normalised coordinates ``xs`` (W,), ``ys`` (H,), ``xy`` = ys·xs (H, W),
    ``norm`` = |(x, y, 1)| (H, W), the flat pixel index ``flat`` (H, W) intp and ``cols`` (W,)."""

    xs: F32
    ys: F32
    xy: F32
    norm: F32
    flat: NDArray[np.intp]
    cols: F32


@lru_cache(maxsize=8)
def ray_grid(camera: PinholeCamera) -> RayGrid:
    """Cached :class:`RayGrid` of ``camera`` (arrays are read-only)."""
    W, H = camera.size_px()
    xs, ys = camera.ray_xy()
    xy = ys[:, None] * xs[None, :]
    norm = np.sqrt(xs[None, :] ** 2 + ys[:, None] ** 2 + 1.0).astype(np.float32)
    flat = np.arange(W * H, dtype=np.intp).reshape(H, W)
    cols = np.arange(W, dtype=np.float32)
    for a in (xs, ys, xy, norm, flat, cols):
        a.setflags(write=False)
    return RayGrid(xs, ys, xy, norm, flat, cols)


@dataclass(frozen=True)
class KinectNoise:
    """Parameters of the Kinect v1 depth-noise model; every effect can be switched off.

    ``baseline_m`` is the projector's offset along +x of the depth optical frame (the Kinect v1
    projector sits 7.5 cm to the IR camera's right, so the shadow band lies left of foreground
    objects). Grazing returns drop with a probability ramping from 0 to 1 over
    ``grazing_deg ± grazing_ramp_deg/2``. On the far side of a depth jump larger than
    ``edge_jump_m``, a pixel is mixed (a random blend of the two depths) with ``mixed_prob`` or
    lost with ``edge_drop_prob``. Dark-hair drop-outs are drawn on ``hair_block_px`` blocks.
    ``invalid_columns`` (at 640 px, scaled) at the ``invalid_side`` edge never return.
    """

    lateral: bool = True
    lateral_sigma_px: float = 0.8
    axial: bool = True
    quantize: bool = True
    shadows: bool = True
    baseline_m: float = 0.075
    grazing: bool = True
    grazing_deg: float = 70.0
    grazing_ramp_deg: float = 8.0
    mixed: bool = True
    edge_jump_m: float = 0.04
    mixed_prob: float = 0.25
    edge_drop_prob: float = 0.25
    hair: bool = True
    hair_block_px: int = 3
    min_range_m: float = 0.45
    max_range_m: float = 4.0
    invalid_columns: int = 8
    invalid_side: str = "right"

    def __post_init__(self) -> None:
        if self.invalid_side not in ("left", "right"):
            raise ValueError(f"invalid_side must be 'left' or 'right', not {self.invalid_side!r}")


# --- noise formulas --------------------------------------------------------------------------

def kinect_axial_sigma_m(z_m: ArrayLike, theta_rad: ArrayLike) -> NDArray:
    """Axial depth noise σz [m] at depth ``z_m`` [m] and incidence ``theta_rad`` [rad].

    ``σz = 0.0012 + 0.0019 (z − 0.4)² + (0.0001/√z)·θ²/(π/2 − θ)²`` (Nguyen et al. 2012); θ is
    clipped just below π/2. Broadcasts; float32 in, float32 out.
    """
    z = np.asarray(z_m)
    th = np.minimum(np.asarray(theta_rad), 1.55)
    r = th / (np.pi / 2 - th)
    dz = z - 0.4
    return 0.0012 + 0.0019 * dz * dz + 0.0001 * r * r / np.sqrt(z)


def kinect_lateral_sigma_px(theta_rad: ArrayLike) -> NDArray:
    """Lateral noise σ [px] at incidence ``theta_rad``: ``0.8 + 0.035·θ/(π/2 − θ)``."""
    th = np.minimum(np.asarray(theta_rad, dtype=float), 1.55)
    return 0.8 + 0.035 * th / (np.pi / 2 - th)


def depth_to_disparity(z_m: ArrayLike) -> NDArray:
    """Continuous raw disparity ``d`` of depth ``z_m`` [m] (inverse of the 11-bit formula)."""
    return (DISP_A - 1.0 / np.asarray(z_m)) / DISP_B


def disparity_to_depth(d: ArrayLike) -> NDArray:
    """Depth [m] of raw disparity ``d``: ``1 / (3.3309495161 − 0.0030711016·d)``."""
    return 1.0 / (DISP_A - DISP_B * np.asarray(d))


def quantize_depth(z_m: ArrayLike) -> NDArray:
    """Depth [m] rounded to the nearest integer 11-bit disparity (clipped to 0 … 2046)."""
    z = np.asarray(z_m)
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.clip(np.rint((DISP_A - 1.0 / z) * (1.0 / DISP_B)), 0, 2046)
        return (1.0 / (DISP_A - DISP_B * d)).astype(z.dtype if z.dtype.kind == "f" else float)


def quantization_step_m(z_m: ArrayLike) -> NDArray:
    """Local depth step [m] of one disparity unit at ``z_m``: ``≈ 0.00307·z²``."""
    z = np.asarray(z_m)
    return DISP_B * z * z


def projector_shadow_mask(depth_m: NDArray, camera: PinholeCamera, baseline_m: float) -> NDArray:
    """(H, W) bool: pixels whose surface the projector cannot light.

    The projector sits at ``(baseline_m, 0, 0)`` of the optical frame, so epipolar lines are image
    rows. A pixel at column u with depth z appears in the projector at ``u − fx·b/z``; it is
    shadowed when a pixel farther along the row towards the projector maps at or before it.
    ``depth_m`` uses inf (or NaN) for "no surface", which never casts a shadow.
    """
    z = np.where(np.isfinite(depth_m), depth_m, np.inf).astype(np.float32, copy=False)
    return _shadow(z, camera, baseline_m)


def _shadow(z: F32, camera: PinholeCamera, baseline_m: float) -> NDArray[np.bool_]:
    """:func:`projector_shadow_mask` of a float32 depth with inf (never NaN) for no surface."""
    k = np.float32(camera.fx * baseline_m)
    with np.errstate(divide="ignore"):
        up = np.divide(k, z)
    np.subtract(ray_grid(camera).cols[None, :], up, out=up)
    shadow = np.zeros(z.shape, bool)
    if baseline_m > 0:
        m = np.minimum.accumulate(up[:, ::-1], axis=1)[:, ::-1]
        np.greater_equal(up[:, :-1], m[:, 1:], out=shadow[:, :-1])
    elif baseline_m < 0:
        m = np.maximum.accumulate(up, axis=1)
        np.less_equal(up[:, 1:], m[:, :-1], out=shadow[:, 1:])
    return shadow


# --- random tables -----------------------------------------------------------------------------

@lru_cache(maxsize=1)
def _normal_table() -> F32:
    """65536 standard-normal quantiles (indexed by a uniform uint16), rescaled to unit variance."""
    from scipy.special import ndtri

    q = ndtri((np.arange(65536) + 0.5) / 65536.0)
    q /= np.sqrt(np.mean(q * q))
    q = q.astype(np.float32)
    q.setflags(write=False)
    return q


def standard_normal_f32(rng: np.random.Generator, shape: tuple[int, ...]) -> F32:
    """Standard-normal float32 samples by table lookup of uniform uint16 (fast, tails ±4.3σ)."""
    return np.take(_normal_table(), rng.integers(0, 65536, size=shape, dtype=np.uint16))


@lru_cache(maxsize=8)
def _jitter_tables(sigma_px: float, width: int) -> tuple[NDArray[np.int32], NDArray[np.int32],
                                                         NDArray[np.intp]]:
    """Offsets for a uniform uint16 index: ``du``, ``dv`` (65536,) two independent rounded normals
    of σ = ``sigma_px`` (low byte draws du, high byte dv, 256 quantiles each) and the flat offset
    ``dv·width + du``."""
    from scipy.special import ndtri

    q = np.rint(sigma_px * ndtri((np.arange(256) + 0.5) / 256.0)).astype(np.int32)
    idx = np.arange(65536)
    du, dv = q[idx & 255], q[idx >> 8]
    flat = (dv * width + du).astype(np.intp)
    for a in (du, dv, flat):
        a.setflags(write=False)
    return du, dv, flat


@lru_cache(maxsize=8)
def _border_pixels(camera: PinholeCamera, margin: int) -> tuple[NDArray[np.intp], ...]:
    """Flat indices, rows and columns of the pixels within ``margin`` of the image border."""
    W, H = camera.size_px()
    m = np.zeros((H, W), bool)
    m[:margin] = m[-margin:] = True
    m[:, :margin] = m[:, -margin:] = True
    flat = np.flatnonzero(m)
    v, u = np.divmod(flat, W)
    return flat, v, u


def lateral_jitter_index(camera: PinholeCamera, rng: np.random.Generator, sigma_px: float,
                         theta_rad: F32 | None = None) -> NDArray[np.intp]:
    """(H, W) flat source indices: each pixel reads a neighbour offset by rounded normal steps.

    The steps have σ = ``sigma_px``; where ``theta_rad`` is given, pixels beyond 1.2 rad (where
    :func:`kinect_lateral_sigma_px` exceeds 0.92 px) get a second draw with that wider σ.
    Offsets are clamped at the image border.
    """
    W, H = camera.size_px()
    r = rng.integers(0, 65536, size=(H, W), dtype=np.uint16)
    du_t, dv_t, flat_t = _jitter_tables(round(float(sigma_px), 3), W)
    src = np.take(flat_t, r)
    src += ray_grid(camera).flat
    reach = int(np.abs(du_t).max(initial=0))
    if reach > 0:
        b, bv, bu = _border_pixels(camera, min(reach, H // 2, W // 2))
        rb = r.ravel()[b]
        src.ravel()[b] = (np.clip(bv + dv_t[rb], 0, H - 1) * W
                          + np.clip(bu + du_t[rb], 0, W - 1))
    if theta_rad is not None:
        wide = np.flatnonzero(theta_rad > 1.2)   # σ(1.2 rad) ≈ 0.92 px
        if wide.size:
            s = kinect_lateral_sigma_px(theta_rad.ravel()[wide])
            off = np.rint(s[:, None] * rng.standard_normal((wide.size, 2))).astype(np.int64)
            v, u = np.divmod(wide, W)
            src.ravel()[wide] = (np.clip(v + off[:, 1], 0, H - 1) * W
                                 + np.clip(u + off[:, 0], 0, W - 1))
    return src


# --- the full model ----------------------------------------------------------------------------

def apply_kinect_noise(camera: PinholeCamera, depth_exact_m: F32, cos_theta: F32,
                       hair_dropout: F32 | None, rng: np.random.Generator,
                       model: KinectNoise = KinectNoise()) -> tuple[F32, NDArray[np.intp] | None]:
    """Kinect v1 depth [m] (NaN = no return) from exact geometry.

    ``depth_exact_m`` (H, W) float32 z-depth with inf where no surface; ``cos_theta`` (H, W)
    cosine of the angle between the surface normal and the ray; ``hair_dropout`` (H, W) or None,
    the per-pixel probability that dark hair returns nothing. Returns the noisy depth and the flat
    source index of each pixel after lateral jitter (None when ``model.lateral`` is off), so that
    per-pixel labels can follow the depth. The inputs are not modified. (Operations run in place
    on a few buffers: fresh full-image temporaries cost more than the arithmetic.)
    """
    W, H = camera.size_px()
    if depth_exact_m.shape != (H, W) or cos_theta.shape != (H, W):
        raise ValueError(f"depth shape {depth_exact_m.shape} does not match camera {W}x{H}")
    f32 = np.float32
    theta = np.clip(cos_theta, 0.0, 1.0).astype(f32, copy=False)
    np.arccos(theta, out=theta)
    src = None
    if model.lateral:
        src = lateral_jitter_index(camera, rng, model.lateral_sigma_px, theta)
        z = np.take(depth_exact_m, src)
        theta = np.take(theta, src)
        if hair_dropout is not None:
            hair_dropout = np.take(hair_dropout, src)
    else:
        z = np.array(depth_exact_m, dtype=f32)
    lost = np.isinf(z)
    lost |= np.isnan(z)
    if model.mixed:
        _mix_edges(z, lost, model, rng)
    if model.shadows and model.baseline_m != 0:
        lost |= _shadow(z, camera, model.baseline_m)
    if model.grazing:
        _drop_grazing(theta, lost, model, rng)
    if model.hair and hair_dropout is not None:
        _drop_hair(hair_dropout, lost, model, rng)
    np.copyto(z, f32(1.0), where=lost)         # finite placeholder; masked again at the end
    buf = np.empty_like(z)
    if model.axial:
        sigma = _axial_sigma_inplace(z, theta)   # reuses theta's buffer
        sigma *= sigma
        if model.quantize:                       # σz is the spread after quantisation
            np.multiply(z, z, out=buf)
            buf *= f32(DISP_B)
            buf *= buf
            buf *= f32(1.0 / 12.0)
            sigma -= buf
            np.maximum(sigma, 0.0, out=sigma)
        np.sqrt(sigma, out=sigma)
        sigma *= standard_normal_f32(rng, (H, W))
        z += sigma
    if model.quantize:
        _quantize_inplace(z, buf)
    lost |= z < model.min_range_m
    lost |= z > model.max_range_m
    n_bad = int(round(model.invalid_columns * W / REF_WIDTH))
    if n_bad > 0:
        if model.invalid_side == "right":
            lost[:, W - n_bad:] = True
        else:
            lost[:, :n_bad] = True
    np.copyto(z, f32(np.nan), where=lost)
    return z, src


def _axial_sigma_inplace(z: F32, theta: F32) -> F32:
    """:func:`kinect_axial_sigma_m` of float32 ``z`` (> 0), overwriting ``theta``'s buffer."""
    th = np.minimum(theta, 1.55, out=theta)
    r = np.subtract(np.pi / 2, th)
    np.divide(th, r, out=r)
    r *= r
    sq = np.sqrt(z, out=th)
    np.divide(r, sq, out=r)
    r *= 0.0001
    dz = np.subtract(z, 0.4, out=sq)
    dz *= dz
    dz *= 0.0019
    dz += 0.0012
    dz += r
    return dz


def _quantize_inplace(z: F32, buf: F32) -> None:
    """:func:`quantize_depth` of float32 ``z`` (> 0) in place, using ``buf`` as scratch."""
    np.divide(1.0, z, out=buf)
    np.subtract(DISP_A, buf, out=buf)
    buf *= 1.0 / DISP_B
    np.rint(buf, out=buf)
    np.clip(buf, 0, 2046, out=buf)
    buf *= -DISP_B
    buf += DISP_A
    np.divide(1.0, buf, out=z)


def _mix_edges(z: F32, lost: NDArray[np.bool_], model: KinectNoise,
               rng: np.random.Generator) -> None:
    """In place: far-side pixels of depth jumps become blends of the two depths, or are lost."""
    near = np.full_like(z, np.inf)
    near[:, 1:] = z[:, :-1]
    np.minimum(near[:, :-1], z[:, 1:], out=near[:, :-1])
    np.minimum(near[1:], z[:-1], out=near[1:])
    np.minimum(near[:-1], z[1:], out=near[:-1])
    with np.errstate(invalid="ignore"):
        np.subtract(z, near, out=near)           # now the jump to the nearest neighbour
        cand = np.flatnonzero(near > model.edge_jump_m)
    if cand.size == 0:
        return
    zf = z.ravel()
    cand = cand[np.isfinite(zf[cand])]
    zn = zf[cand] - near.ravel()[cand]
    r = rng.random(cand.size)
    lam = rng.random(cand.size).astype(np.float32)
    mix = r < model.mixed_prob
    zf[cand[mix]] = zn[mix] + lam[mix] * (zf[cand[mix]] - zn[mix])
    drop = cand[(r >= model.mixed_prob) & (r < model.mixed_prob + model.edge_drop_prob)]
    lost.ravel()[drop] = True


def _drop_grazing(theta: F32, lost: NDArray[np.bool_], model: KinectNoise,
                  rng: np.random.Generator) -> None:
    """In place: lose returns at grazing incidence (probability ramps around ``grazing_deg``)."""
    lo = np.deg2rad(model.grazing_deg - model.grazing_ramp_deg / 2)
    ramp = max(np.deg2rad(model.grazing_ramp_deg), 1e-6)
    cand = np.flatnonzero(theta > lo)
    if cand.size:
        p = (theta.ravel()[cand] - lo) / ramp
        lost.ravel()[cand[rng.random(cand.size) < p]] = True


def _drop_hair(p_drop: F32, lost: NDArray[np.bool_], model: KinectNoise,
               rng: np.random.Generator) -> None:
    """In place: dark-hair pixels lose their return, in coherent blocks of ``hair_block_px``."""
    cand = np.flatnonzero(p_drop > 0)
    if cand.size == 0:
        return
    H, W = lost.shape
    b = max(1, int(model.hair_block_px))
    field = rng.random(((H + b - 1) // b, (W + b - 1) // b))
    v, u = np.divmod(cand, W)
    lost.ravel()[cand[field[v // b, u // b] < p_drop.ravel()[cand]]] = True


# --- 16UC1 millimetres ---------------------------------------------------------------------------

def depth_to_mm(depth_m: ArrayLike) -> NDArray[np.uint16]:
    """16UC1 depth [mm] (0 = no return) from depth [m] with NaN holes; rounds to the nearest mm.

    Non-finite, non-positive and beyond-65.535 m values become 0.
    """
    z = np.asarray(depth_m, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        mm = np.rint(z * 1000.0)
        ok = np.isfinite(mm) & (mm > 0) & (mm <= 65535)
    return np.where(ok, mm, 0).astype(np.uint16)


def mm_to_depth(mm: ArrayLike) -> F32:
    """Depth [m] float32 with NaN for 0 from 16UC1 millimetres."""
    a = np.asarray(mm)
    if a.dtype.kind not in "ui":
        raise ValueError(f"millimetre depth must be an integer array, not {a.dtype}")
    z = a.astype(np.float32) * np.float32(0.001)
    z[a == 0] = np.nan
    return z
