"""Depth frames → half-resolution range integral images, patch grids and rectangle features.

A depth frame (``(H, W)`` float metres with NaN/0 for no return, or uint16 millimetres with 0) is
reduced to ``(H/2, W/2)`` cells: each cell keeps the number of valid pixels (0…4) and the sum of
their *range* (distance along the ray, ``z·|(x, y, 1)|``) in millimetres. Range, not z-depth, so
that a head seen off-axis looks like a head seen on the axis. One float64 integral image of
``count·2³⁴ + sum_mm`` (exact integers below 2⁵³, see :data:`COUNT_SCALE`) gives the mean range
over any rectangle of cells in O(1), ignoring holes.

A *patch* is centred on a cell with valid depth; its side is :attr:`PatchGeometry.side_m`
(metric), i.e. ``unit_px = f_half·side_m / (UNITS·z)`` cells per patch unit at depth ``z``.
A binary test compares the mean range of two rectangles of the patch, given in patch units
``(x0, x1, y0, y1)`` in ``[−UNITS/2, UNITS/2]``; a rectangle covers the cells
``floor(c + x0·u) … floor(c + x1·u)`` (at least one cell), clipped to the image. An empty
rectangle (no valid cell) has the mean range :data:`EMPTY_MM`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from headadapt_cli.camera import PinholeCamera
from headadapt_cli.errors import InputError

#: Patch side in units; rectangle coordinates are integers in [−UNITS/2, UNITS/2].
UNITS = 32
#: Packing of the integral image: value = count·COUNT_SCALE + sum_mm. Sums stay below 2³⁴ and
#: values below 2⁵³ for images up to 640x480 (about 1.3 Mpx), so float64 holds them exactly.
COUNT_SCALE = 2.0 ** 34
INV_COUNT_SCALE = 2.0 ** -34
MAX_PIXELS = 1_300_000
#: Longest range kept [mm]; farther returns count as holes (keeps the packed sums exact).
MAX_RANGE_MM = 10000
#: Mean range [mm] of a rectangle without a valid cell (a hole reads as "far away").
EMPTY_MM = np.float32(12000.0)


@dataclass(frozen=True, eq=False)
class DepthCells:
    """The mean z-depth ``z_m`` ``(H, W)`` [m] of a frame's cells (NaN without a valid pixel)
    and the intrinsics ``fx, fy, cx, cy`` of the cell grid [cells], each cell ``step`` cells of
    the half-resolution grid across: what the checks of a fitted head's surroundings read
    (:class:`RangeImage` is one; :meth:`RangeImage.coarse` a smaller one, kept with a refused
    frame for the session mode)."""

    z_m: NDArray[np.floating]
    fx: float
    fy: float
    cx: float
    cy: float
    #: cells of the half-resolution grid per cell here (1: a :class:`RangeImage`)
    step: int = field(default=1, kw_only=True)

    @property
    def width(self) -> int:
        return int(self.z_m.shape[1])

    @property
    def height(self) -> int:
        return int(self.z_m.shape[0])

    def box_around(self, c_m: NDArray, radius_m: float) -> tuple[int, int, int, int]:
        """Cell bounds ``(u0, u1, v0, v1)`` (end-exclusive, clipped to the image) of the square
        that holds a ball of ``radius_m`` [m] about the camera-frame point ``c_m``, at its
        depth; empty (u0 ≥ u1 or v0 ≥ v1) when the ball projects outside the image."""
        z = float(c_m[2])
        uc, vc = c_m[0] / z * self.fx + self.cx, c_m[1] / z * self.fy + self.cy
        rad = self.fx * radius_m / z
        return (max(int(uc - rad), 0), min(int(uc + rad) + 1, self.width),
                max(int(vc - rad), 0), min(int(vc + rad) + 1, self.height))


@dataclass(frozen=True, eq=False)
class RangeImage(DepthCells):
    """Half-resolution cells of one depth frame.

    ``z_m`` ``(H, W)`` float32 mean z-depth of the cell [m] (NaN without a valid pixel);
    ``fx, fy, cx, cy`` the intrinsics of the cell grid [cells]; ``ii`` flat ``(H+1)·(W+1)``
    packed float64 integral image; ``count`` ``(H, W)`` valid pixels per cell.
    """

    ii: NDArray[np.float64]
    count: NDArray[np.uint8]

    def coarse(self, step: int) -> DepthCells:
        """Every ``step``-th cell's depth as float16 (about 1 mm at 2 m): 38 kB for a 640x480
        frame at step 2."""
        z = np.ascontiguousarray(self.z_m[::step, ::step], dtype=np.float16)
        return DepthCells(z, self.fx / step, self.fy / step, self.cx / step, self.cy / step,
                          step=self.step * step)

    def points(self, v: NDArray, u: NDArray) -> NDArray[np.float64]:
        """(N, 3) camera-frame points [m] of cells ``(v, u)`` at their mean z-depth."""
        z = self.z_m[v, u].astype(float)
        return np.stack([(u - self.cx) / self.fx * z, (v - self.cy) / self.fy * z, z], -1)


_NORM_CACHE: dict[tuple, NDArray[np.float32]] = {}


def _ray_norm(H: int, W: int, intr: PinholeCamera) -> NDArray[np.float32]:
    """``|(x, y, 1)|`` at the cell centres (cached per shape and intrinsics)."""
    key = (H, W, intr)
    out = _NORM_CACHE.get(key)
    if out is None:
        x = ((np.arange(W) * 2 + 0.5 - intr.cx) / intr.fx).astype(np.float32)
        y = ((np.arange(H) * 2 + 0.5 - intr.cy) / intr.fy).astype(np.float32)
        out = np.sqrt(x[None, :] ** 2 + y[:, None] ** 2 + 1.0).astype(np.float32)
        if len(_NORM_CACHE) > 16:
            _NORM_CACHE.clear()
        _NORM_CACHE[key] = out
    return out


def check_depth(depth: object, what: str = "depth image") -> NDArray:
    """The depth array, or :class:`InputError` for a wrong shape or dtype."""
    a = np.asarray(depth)
    if a.ndim != 2:
        raise InputError(f"{what} must be 2-D (H, W), not of shape {a.shape}")
    if a.shape[0] < 16 or a.shape[1] < 16:
        raise InputError(f"{what} of {a.shape[1]}x{a.shape[0]} px is too small (16x16 at least)")
    if a.size > MAX_PIXELS:
        raise InputError(f"{what} of {a.shape[1]}x{a.shape[0]} px is too large "
                         f"(at most {MAX_PIXELS} px)")
    if a.dtype.kind == "f":
        return a
    if a.dtype == np.uint16:
        return a
    raise InputError(f"{what} must be float metres (32FC1) or uint16 millimetres (16UC1), "
                     f"not {a.dtype}")


def prepare(depth: ArrayLike, intr: PinholeCamera) -> RangeImage:
    """:class:`RangeImage` of a depth frame: float [m] (NaN or ≤ 0 = no return) or uint16 [mm]."""
    from headadapt_cli.headpose.kernels import range_cells

    a = check_depth(depth)
    H, W = (a.shape[0] // 2) * 2, (a.shape[1] // 2) * 2
    mm = a.dtype == np.uint16
    a = np.ascontiguousarray(a[:H, :W] if mm else a[:H, :W].astype(np.float32, copy=False))
    ii, z_m, count = range_cells(a, mm, _ray_norm(H // 2, W // 2, intr), COUNT_SCALE,
                                 float(MAX_RANGE_MM))
    return RangeImage(z_m, intr.fx / 2, intr.fy / 2, (intr.cx - 0.5) / 2, (intr.cy - 0.5) / 2,
                      ii.reshape(-1), count)


@dataclass(frozen=True)
class PatchGeometry:
    """Metric patch side ``side_m`` [m] and the depth range ``[z_min_m, z_max_m]`` [m] of the
    cells that can centre a patch (the foreground)."""

    side_m: float = 0.16
    z_min_m: float = 0.4
    z_max_m: float = 2.0

    def unit_px(self, f_cells: float, z_m: NDArray) -> NDArray[np.float32]:
        """Cells per patch unit at depth ``z_m``."""
        return (np.float32(f_cells * self.side_m / UNITS) / z_m).astype(np.float32)


def foreground(ri: RangeImage, geom: PatchGeometry, min_count: int = 3) -> NDArray[np.bool_]:
    """(H, W) cells that can centre a patch: ≥ ``min_count`` valid pixels, depth in range."""
    with np.errstate(invalid="ignore"):
        return (ri.count >= min_count) & (ri.z_m >= geom.z_min_m) & (ri.z_m <= geom.z_max_m)


def _means(s: NDArray[np.float64]) -> NDArray[np.float64]:
    """Mean range [mm] of packed rectangle sums (EMPTY_MM where no valid cell)."""
    n = np.floor(s * INV_COUNT_SCALE)
    tot = s - n * COUNT_SCALE
    out = np.full(s.shape, EMPTY_MM, np.float64)
    np.divide(tot, n, out=out, where=n > 0)
    return out


def rect_feature(ii: NDArray[np.float64], row: int, xlim: int, ylim: int, uc: NDArray,
                 vc: NDArray, unit: NDArray, rects: NDArray) -> NDArray[np.float64]:
    """Mean range of rectangle 1 minus that of rectangle 2 [mm] for M patches of one image.

    ``ii`` the packed integral image (flat), ``row`` its row length (W+1), ``xlim``/``ylim``
    the cell width/height; ``uc, vc`` (M,) float32 patch centres in cell coordinates (cell i
    spans [i, i+1)), ``unit`` (M,) float32 cells per unit; ``rects`` (8, M) float32 rows
    ``x0a, x1a, x0b, x1b, y0a, y1a, y0b, y1b`` in patch units (see :data:`RECT_ROWS`).
    """
    c = rects * unit
    c[:4] += uc
    c[4:] += vc
    np.floor(c, out=c)
    c[1::2] += np.float32(1.0)
    np.clip(c[:4], 0, xlim, out=c[:4])
    np.clip(c[4:], 0, ylim, out=c[4:])
    c[4:] *= np.float32(row)
    idx = (c[_YI] + c[_XI]).astype(np.intp)
    v = np.take(ii, idx)
    m = _means(v[0::4] - v[1::4] - v[2::4] + v[3::4])
    return m[0] - m[1]


#: Rows of the (8, ·) rectangle layout taken from ``(x0, x1, y0, y1)`` of rectangles a and b.
RECT_ROWS = np.array([0, 1, 4, 5, 2, 3, 6, 7])
_YI = np.array([5, 5, 4, 4, 7, 7, 6, 6])
_XI = np.array([1, 0, 1, 0, 3, 2, 3, 2])


def rect_feature_grid(ii: NDArray[np.float64], base: NDArray, row: NDArray, xlim: NDArray,
                      ylim: NDArray, uc: NDArray, vc: NDArray, unit: NDArray,
                      rects: NDArray) -> NDArray[np.float64]:
    """(K, n) features of K rectangle pairs ``rects`` (K, 8) on n patches (training).

    Same arithmetic as :func:`rect_feature` (identical values), arranged for every pair of a
    feature and a patch; ``rects`` in the ``x0a, x1a, y0a, y1a, x0b, x1b, y0b, y1b`` order of
    the model file; per-patch arrays (n,): ``base``, ``row``, ``xlim``, ``ylim``, ``uc``, ``vc``,
    ``unit``.
    """
    u = unit[None, :, None]
    lx = rects[:, None, [0, 1, 4, 5]] * u + uc[None, :, None]
    ly = rects[:, None, [2, 3, 6, 7]] * u + vc[None, :, None]
    np.floor(lx, out=lx)
    np.floor(ly, out=ly)
    lx[..., 1::2] += 1.0
    ly[..., 1::2] += 1.0
    X = np.clip(lx, 0, xlim[None, :, None]).astype(np.int64)
    Y = np.clip(ly, 0, ylim[None, :, None]).astype(np.int64)
    Y *= row[None, :, None]
    Y += base[None, :, None]
    out = []
    for r in (0, 2):
        y0, y1, x0, x1 = Y[..., r], Y[..., r + 1], X[..., r], X[..., r + 1]
        out.append(_means(ii[y1 + x1] - ii[y1 + x0] - ii[y0 + x1] + ii[y0 + x0]))
    return out[0] - out[1]
