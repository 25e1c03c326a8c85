"""The head-pose model file: a compressed ``.npz`` of node arrays, shape model and settings.

Arrays: the forest's node arrays (:class:`Forest`), the refinement's head shape model (optional:
its distance fields as float16, grid origin and voxel size) and
``meta``, a JSON document: ``format`` (:data:`MODEL_FORMAT`), ``version``, the patch geometry,
estimator and refinement settings, and ``training`` (command, seed, frame specification,
hyper-parameters, validation figures). The package ships one model (:func:`default_model_path`).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from headadapt_cli.atomic import OutputKind, npz_meta
from headadapt_cli.errors import InputError, SchemaError
from headadapt_cli.headpose.features import PatchGeometry
from headadapt_cli.headpose.forest import Forest
from headadapt_cli.headpose.params import EstimatorParams
from headadapt_cli.headpose.refine import RefineParams
from headadapt_cli.headpose.shape import HeadShapeModel

MODEL_FORMAT = "headadapt-headpose-forest"
MODEL_VERSION = 2
_FOREST_ARRAYS = {f.name: f.type for f in fields(Forest) if f.init}
_DTYPES = {"roots": np.int32, "left": np.int32, "rects": np.int8, "thr": np.float32,
           "p_head": np.float32, "offset_m": np.float32, "rotvec": np.float32,
           "var_offset_m2": np.float32, "var_rot_rad2": np.float32, "n_samples": np.int32}


@dataclass(frozen=True, eq=False)
class HeadPoseModel:
    """A trained estimator: forest, patch geometry, test-time settings, optional refinement
    (head shape model and fit settings), and ``training`` (how it was made and its validation
    figures)."""

    forest: Forest
    geometry: PatchGeometry
    estimator: EstimatorParams
    shape: HeadShapeModel | None = None
    refine: RefineParams | None = None
    training: dict = field(default_factory=dict)

    def with_settings(self, **changes) -> HeadPoseModel:
        """A copy with some estimator settings changed (``refine=False`` drops refinement)."""
        from dataclasses import replace

        refine = self.refine
        if changes.pop("refine", True) is False:
            refine = None
        return replace(self, estimator=replace(self.estimator, **changes), refine=refine)


def default_model_path() -> Path:
    """The model shipped with the package."""
    return Path(__file__).resolve().parent.parent / "data" / "headpose_model.npz"


def _is_model(path: Path) -> str | None:
    """None if ``path`` is a head-pose model headadapt wrote, else why not."""
    if (npz_meta(path) or {}).get("format") != MODEL_FORMAT:
        return f"not an .npz whose meta has format {MODEL_FORMAT!r}"
    return None


#: the head-pose model as an output: replaced by ``--force`` only when headadapt wrote it
HEADPOSE_MODEL = OutputKind("a head-pose model", recognise=_is_model)


def save_model(path: str | Path, model: HeadPoseModel) -> None:
    """Write ``model`` atomically as a compressed ``.npz``."""
    from headadapt_cli.atomic import atomic_file

    meta = {
        "format": MODEL_FORMAT, "version": MODEL_VERSION,
        "geometry": asdict(model.geometry), "estimator": asdict(model.estimator),
        "refine": None if model.refine is None else asdict(model.refine),
        "training": model.training,
    }
    arrays = {k: np.asarray(getattr(model.forest, k), _DTYPES[k]) for k in _DTYPES}
    if model.shape is not None:
        arrays["shape_fields"] = model.shape.fields.astype(np.float16)
        arrays["shape_origin_m"] = model.shape.origin_m
        arrays["shape_voxel_m"] = np.array(model.shape.voxel_m)
    arrays["meta"] = np.frombuffer(json.dumps(meta, sort_keys=True).encode(), np.uint8)
    with atomic_file(path, kind=HEADPOSE_MODEL) as tmp, open(tmp, "wb") as f:
        # numpy's stub matches **arrays against allow_pickle: bool as well
        np.savez_compressed(f, **arrays)  # type: ignore[arg-type]


def load_model(path: str | Path | None = None) -> HeadPoseModel:
    """The model at ``path`` (default: the shipped one); :class:`SchemaError` if it is not one."""
    p = default_model_path() if path is None else Path(path)
    if path is None:
        return _load_cached(str(p))
    return _load(p)


@lru_cache(maxsize=2)
def _load_cached(path: str) -> HeadPoseModel:
    return _load(Path(path))


def _load(path: Path) -> HeadPoseModel:
    if not path.is_file():
        raise InputError("no such head-pose model file", path=path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError) as err:
        raise SchemaError(f"not a head-pose model (.npz) ({err})", path=path) from err
    try:
        meta = json.loads(bytes(data.pop("meta")).decode())
    except (KeyError, ValueError, UnicodeDecodeError) as err:
        raise SchemaError("head-pose model has no readable 'meta' entry", path=path) from err
    if meta.get("format") != MODEL_FORMAT:
        raise SchemaError(f"not a head-pose model (format {meta.get('format')!r})", path=path)
    if meta.get("version") != MODEL_VERSION:
        raise SchemaError(f"head-pose model version {meta.get('version')} is not supported "
                          f"(expected {MODEL_VERSION})", path=path)
    missing = [k for k in _DTYPES if k not in data]
    if missing:
        raise SchemaError(f"head-pose model lacks arrays {', '.join(missing)}", path=path)
    arrays = {k: np.ascontiguousarray(data[k], _DTYPES[k]) for k in _DTYPES}
    _check_forest(arrays, path)
    forest = Forest(**arrays)
    shape = None
    if "shape_fields" in data:
        fields = data["shape_fields"]
        if fields.ndim != 4 or fields.shape[3] < 1 or min(fields.shape[:3]) < 2:
            raise SchemaError(f"head-pose model's shape fields have shape {fields.shape}, "
                              "expected (nx, ny, nz, 1 + modes)", path=path)
        shape = HeadShapeModel(fields.astype(np.float32), data["shape_origin_m"].astype(float),
                               float(data["shape_voxel_m"]))
    try:
        geometry = PatchGeometry(**meta["geometry"])
        estimator = EstimatorParams(**meta["estimator"])
        refine = None
        if meta.get("refine") is not None:
            r = dict(meta["refine"])
            values: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v
                                      for k, v in r.items()}
            refine = RefineParams(**values)
    except (KeyError, TypeError) as err:
        raise SchemaError(f"head-pose model settings are incomplete ({err})", path=path) from err
    if refine is not None and shape is None:
        raise SchemaError("head-pose model asks for refinement but has no shape model",
                          path=path)
    return HeadPoseModel(forest, geometry, estimator, shape, refine, meta.get("training", {}))


def _check_forest(a: dict, path: Path) -> None:
    """Shapes and child links of the node arrays (before they become a :class:`Forest`)."""
    left, roots = a["left"], a["roots"]
    n = left.size
    ok = (left.ndim == 1 and a["rects"].shape == (n, 8) and a["offset_m"].shape == (n, 3)
          and a["rotvec"].shape == (n, 3)
          and all(a[k].shape == (n,) for k in ("thr", "p_head", "var_offset_m2", "var_rot_rad2",
                                              "n_samples")))
    if ok:
        inner = np.flatnonzero(left >= 0)
        ok = (roots.ndim == 1 and roots.size > 0 and bool(np.all((roots >= 0) & (roots < n)))
              and bool(np.all(left[inner] + 1 < n)) and bool(np.all(left[inner] > inner)))
    if not ok:
        raise SchemaError("head-pose model's forest arrays are inconsistent", path=path)
