"""Head tracks: read CSV/Parquet files, clean them, and sample them on the control clock.

Head-track file: columns ``time,x,y,z,qx,qy,qz,qw`` — seconds, metres, ``T_base_head`` (the
head frame of METHOD.md in the robot base frame). Cleaning, counted in ``HeadTrack.counts``:
NaN rows and zero quaternions are missing samples; non-unit quaternions are normalised; repeated
stamps keep the last sample. Time going backwards, or no valid sample, is refused. Times are
kept in the file's own clock (:mod:`headadapt_cli.clock`): a track is never re-based.

Values are checked before any work (:func:`validate_track_values`): a text cell in a number
column, infinite values, a head farther than ``WORKSPACE_M`` from the base, and times whose
steps say they are in nanoseconds or milliseconds are refused, naming the row, column and value.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from headadapt_cli.atomic import OutputKind
from headadapt_cli.errors import InputError
from headadapt_cli.geometry import ema_filter, normalize_poses
from headadapt_cli.model import HeadTrack
from headadapt_cli.ranges import WORKSPACE_M

TRACK_COLUMNS = ("time", "x", "y", "z", "qx", "qy", "qz", "qw")
#: suffixes of head-track files (any other path is a log)
TRACK_SUFFIXES = (".csv", ".txt", ".parquet")
#: the mark of a head track headadapt wrote: Parquet key-value metadata, a CSV's attribute
HEAD_TRACK_SCHEMA = "headadapt.headtrack/1"
SCHEMA_KEY = "headadapt.schema"
XATTR = "user.headadapt.schema"
#: a median time step at least this large is nanoseconds (in seconds: a sample a day)
NS_STEP_MIN = 1e5
#: a median time step at least this large (and below NS_STEP_MIN) is milliseconds: a head
#: tracked once in 2 s or less often cannot be followed
MS_STEP_MIN = 2.0
#: a time this large is a nanosecond stamp (in seconds: 30 million years)
NS_TIME_MIN = 1e15


# --- value checks (before any cleaning) --------------------------------------------------------

def validate_track_values(t_s: np.ndarray, T_base_head: np.ndarray, source: str = "", *,
                          time_unit: bool = True) -> None:
    """Refuse values no cleaning can make sense of, naming the row (1-based), column and value:
    infinite times, positions or quaternions; a head farther than ``WORKSPACE_M`` from the base;
    times in nanoseconds or milliseconds (by the magnitude of their median step; not checked
    when ``time_unit`` is off, for times converted from a log's stamps). NaN stays a missing
    sample."""
    t = np.asarray(t_s, dtype=float)
    T = np.asarray(T_base_head, dtype=float)
    if T.ndim != 2 or T.shape != (len(t), 7):
        raise InputError(f"head track poses have shape {T.shape}, expected ({len(t)}, 7)",
                         path=source)
    no_time = np.flatnonzero(np.isnan(t))
    if no_time.size:
        raise InputError(f"row {int(no_time[0]) + 1}, column time: empty or NaN (every row "
                         "needs a time; a missing sample has NaN poses)", path=source)
    with np.errstate(invalid="ignore", over="ignore"):
        inf = np.isinf(np.column_stack([t, T]))
        if inf.any():
            i, j = np.argwhere(inf)[0]
            value = t[i] if j == 0 else T[i, j - 1]
            raise InputError(f"row {i + 1}, column {TRACK_COLUMNS[j]}: {value} is not a finite "
                             "number", path=source)
        dist = np.hypot(np.hypot(T[:, 0], T[:, 1]), T[:, 2])
        far = np.flatnonzero(dist > WORKSPACE_M)
    if far.size:
        i = int(far[0])
        x, y, z = T[i, :3]
        raise InputError(f"row {i + 1}: head position ({x:.6g}, {y:.6g}, {z:.6g}) m is "
                         f"{dist[i]:.6g} m from the base, beyond {WORKSPACE_M:g} m (positions "
                         "must be in metres, in the robot base frame)", path=source)
    unit = time_unit_problem(t) if time_unit else None
    if unit is not None:
        raise InputError(unit, path=source)


def time_unit_problem(t_s: np.ndarray) -> str | None:
    """Why times ``t_s`` look like nanoseconds or milliseconds rather than seconds, or None."""
    t = np.asarray(t_s, dtype=float)
    t = t[np.isfinite(t)]
    steps = np.diff(t)
    steps = steps[steps > 0]
    step = float(np.median(steps)) if steps.size else 0.0
    if step >= NS_STEP_MIN or (t.size and float(np.max(np.abs(t))) >= NS_TIME_MIN):
        unit, factor = "nanoseconds", "1e9"
    elif step >= MS_STEP_MIN:
        unit, factor = "milliseconds", "1000"
    else:
        return None
    return (f"column time looks like {unit} (median step {step:.6g}, largest "
            f"{float(np.max(np.abs(t))):.6g}); times must be in seconds: divide them by {factor}")


def _numeric_table(df, path: Path) -> np.ndarray:
    """The track columns as floats; a cell that is not a number (nor empty, nor NaN) is an
    error naming its row (1-based, header excluded), column and value."""
    import pandas as pd

    out = np.empty((len(df), len(TRACK_COLUMNS)))
    for j, name in enumerate(TRACK_COLUMNS):
        col = df[name]
        num = pd.to_numeric(col, errors="coerce")
        text = num.isna().to_numpy() & col.notna().to_numpy()
        if text.any():
            i = int(np.flatnonzero(text)[0])
            raise InputError(f"row {i + 1}, column {name}: {col.iloc[i]!r} is not a number "
                             "(a missing sample is an empty cell or NaN)", path=path)
        try:
            out[:, j] = num.to_numpy(dtype=float)
        except (TypeError, ValueError) as err:
            raise InputError(f"column {name}: not numbers ({err})", path=path) from err
    return out


def clean_head_track(t_s: np.ndarray, T_base_head: np.ndarray, source: str = "",
                     counts: dict[str, int] | None = None) -> HeadTrack:
    """Validate and clean raw samples (see the module docstring); the times are kept as given
    (``t_origin_ns`` the first row's, ``t_s`` from it)."""
    t_s = np.asarray(t_s, dtype=float)
    counts = dict(counts or {})
    if len(t_s) == 0:
        raise InputError("head track has no samples", path=source)
    validate_track_values(t_s, T_base_head, source)
    if not np.isfinite(t_s).all():
        raise InputError("head track has non-finite times", path=source)
    back = np.flatnonzero(np.diff(t_s) < 0)
    if back.size:
        i = int(back[0]) + 1
        raise InputError(f"time goes backwards at row {i + 1} ({t_s[i - 1]:.3f} s -> "
                         f"{t_s[i]:.3f} s)", path=source, time_s=float(t_s[i]))
    T, non_unit = normalize_poses(T_base_head)
    keep = np.ones(len(t_s), dtype=bool)
    keep[:-1] = np.diff(t_s) > 0  # of equal stamps keep the last
    counts["samples"] = len(t_s)
    counts["duplicate_stamps"] = counts.get("duplicate_stamps", 0) + int(np.count_nonzero(~keep))
    t_s, T = t_s[keep], T[keep]
    valid = np.isfinite(T).all(axis=1)
    counts["missing"] = counts.get("missing", 0) + int(np.count_nonzero(~valid))
    counts["normalised"] = counts.get("normalised", 0) + non_unit
    if not valid.any():
        raise InputError("head track has no valid sample (all NaN or zero quaternions)",
                         path=source)
    return HeadTrack(t_s=t_s - t_s[0], T_base_head=T, source=source, counts=counts,
                     t_origin_ns=int(round(float(t_s[0]) * 1e9)))


def is_track_file(path: str | Path) -> bool:
    """Whether ``path`` names a head-track file (CSV or Parquet, by suffix) rather than a log."""
    return Path(path).suffix.lower() in TRACK_SUFFIXES


def read_head_track(path: str | Path) -> HeadTrack:
    """Read a head-track CSV or Parquet file (a log's head is read on the ingest side:
    :func:`headadapt_cli.ingest.track.read_head_track_any`)."""
    path = Path(path)
    if not path.exists():
        raise InputError("no such head-track file", path=path)
    if not is_track_file(path):
        raise InputError(f"not a head-track file: expected {', '.join(TRACK_SUFFIXES)}",
                         path=path)
    return _read_table(path, "parquet" if path.suffix.lower() == ".parquet" else "csv")


def _read_table(path: Path, kind: str) -> HeadTrack:
    import pandas as pd

    try:
        df = pd.read_csv(path) if kind == "csv" else pd.read_parquet(path)
    except Exception as err:  # pandas/pyarrow raise many types for unreadable files
        raise InputError(f"cannot read head-track {kind.upper()} ({err})", path=path) from err
    missing = [c for c in TRACK_COLUMNS if c not in df.columns]
    if missing:
        raise InputError(f"head track lacks column(s) {', '.join(missing)}; expected "
                         f"{','.join(TRACK_COLUMNS)}", path=path)
    data = _numeric_table(df, path)
    validate_track_values(data[:, 0], data[:, 1:], str(path))
    return clean_head_track(data[:, 0], data[:, 1:], source=str(path))


def _is_head_track(path: Path) -> str | None:
    """None if ``path`` is a head track headadapt wrote (it carries the mark), else why not."""
    if written_by_headadapt(path):
        return None
    return (f"it carries no mark {HEAD_TRACK_SCHEMA!r} (headadapt marks the head tracks it "
            "writes: Parquet metadata, a CSV's extended attribute)")


#: a head track as an output: replaced by ``--force`` only when headadapt marked it
HEAD_TRACK = OutputKind("a head track", recognise=_is_head_track)


def write_head_track(path: str | Path, track: HeadTrack) -> None:
    """Write ``track`` as a head-track CSV or Parquet (by suffix), atomically, its times in the
    track's own clock."""
    import pandas as pd

    from headadapt_cli.atomic import atomic_file

    t_s = track.t_origin_ns * 1e-9 + np.asarray(track.t_s)   # the track's own clock
    df = pd.DataFrame(np.column_stack([t_s, track.T_base_head]), columns=TRACK_COLUMNS)
    with atomic_file(path, kind=HEAD_TRACK) as tmp:
        if Path(path).suffix.lower() == ".parquet":
            import pyarrow as pa
            import pyarrow.parquet as pq

            table = pa.Table.from_pandas(df, preserve_index=False)
            table = table.replace_schema_metadata({**(table.schema.metadata or {}),
                                                   SCHEMA_KEY: HEAD_TRACK_SCHEMA.encode()})
            pq.write_table(table, tmp)
        else:  # times to the nanosecond (epoch stamps need 19 digits), the rest to 9 digits
            df["time"] = [f"{t:.9f}" for t in t_s]
            df.to_csv(tmp, index=False, float_format="%.9g")
            mark_written(tmp)


def mark_written(path: Path) -> None:
    """Mark a head-track CSV as headadapt's (an extended attribute: a CSV has no room for one),
    so that ``--force`` may replace it later; where the file system keeps no extended
    attributes the file stays unmarked, and ``--force`` will refuse to replace it."""
    import os

    try:
        os.setxattr(path, XATTR, HEAD_TRACK_SCHEMA.encode())
    except OSError:
        pass


def written_by_headadapt(path: Path) -> bool:
    """Whether a head-track file carries headadapt's mark (Parquet metadata, CSV attribute)."""
    import os

    if path.suffix.lower() == ".parquet":
        import pyarrow.parquet as pq

        try:
            meta = pq.read_schema(path).metadata or {}
        except Exception:  # pyarrow raises many types for files that are not Parquet
            return False
        return meta.get(SCHEMA_KEY.encode()) == HEAD_TRACK_SCHEMA.encode()
    try:
        return os.getxattr(path, XATTR) == HEAD_TRACK_SCHEMA.encode()
    except OSError:
        return False


@dataclass(frozen=True)
class HeadSampler:
    """The filtered head pose the robot would have seen at each control time (causal).

    ``T_base_head_filtered`` (M, 7) is the EMA (eq. 1) of the valid samples at ``t_s``. At a
    control time the newest filtered sample at or before it is used (zero-order hold): before the
    first valid sample the first one, after the end of the track the last one.
    """

    t_s: np.ndarray
    T_base_head_filtered: np.ndarray
    t_end_s: float

    @classmethod
    def from_track(cls, track: HeadTrack, alpha: float, max_gap_s: float) -> HeadSampler:
        valid = track.valid
        t = track.t_s[valid]
        filtered = ema_filter(t, track.T_base_head[valid], alpha, max_gap_s)
        return cls(t_s=t, T_base_head_filtered=filtered, t_end_s=float(track.t_s[-1]))

    def at(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Head poses (N, 7) at times ``t_s`` and the age [s] of the sample used (N,)."""
        t_s = np.atleast_1d(np.asarray(t_s, dtype=float))
        i = np.clip(np.searchsorted(self.t_s, t_s, side="right") - 1, 0, len(self.t_s) - 1)
        return self.T_base_head_filtered[i], t_s - self.t_s[i]
