"""Head tracks: read CSV/Parquet (or a log), clean them, and sample them on the control clock.

Head-track file: columns ``time,x,y,z,qx,qy,qz,qw`` — seconds, metres, ``T_base_head`` (the
head frame of METHOD.md in the robot base frame). Cleaning, counted in ``HeadTrack.counts``:
NaN rows and zero quaternions are missing samples; non-unit quaternions are normalised; repeated
stamps keep the last sample. Time going backwards, or no valid sample, is refused. Times are
kept in the file's own clock (:mod:`headadapt_cli.clock`): a track is never re-based.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from headadapt_cli.errors import InputError
from headadapt_cli.geometry import ema_filter, normalize_poses
from headadapt_cli.model import HeadTrack

TRACK_COLUMNS = ("time", "x", "y", "z", "qx", "qy", "qz", "qw")
#: the mark of a head track headadapt wrote: Parquet key-value metadata, a CSV's attribute
HEAD_TRACK_SCHEMA = "headadapt.headtrack/1"
SCHEMA_KEY = "headadapt.schema"
XATTR = "user.headadapt.schema"


def clean_head_track(t_s: np.ndarray, T_base_head: np.ndarray, source: str = "",
                     counts: dict[str, int] | None = None) -> HeadTrack:
    """Validate and clean raw samples (see the module docstring); the times are kept as given
    (``t_origin_ns`` the first row's, ``t_s`` from it)."""
    t_s = np.asarray(t_s, dtype=float)
    counts = dict(counts or {})
    if len(t_s) == 0:
        raise InputError("head track has no samples", path=source)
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


def read_head_track(path: str | Path, **log_options: object) -> HeadTrack:
    """Read a head-track CSV or Parquet file, or a log that ``ingest`` reads (``log_options``:
    ingest's options, e.g. ``head_topic``)."""
    path = Path(path)
    if not path.exists():
        raise InputError("no such head-track file", path=path)
    suffix = path.suffix.lower()
    if suffix in (".csv", ".txt"):
        return _read_table(path, "csv")
    if suffix == ".parquet":
        return _read_table(path, "parquet")
    from headadapt_cli import ingest  # a robot log

    options = {k: v for k, v in log_options.items() if v is not None}
    return ingest.head_track_from_log(path, **options)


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
    try:
        data = df[list(TRACK_COLUMNS)].apply(pd.to_numeric, errors="coerce").to_numpy(float)
    except ValueError as err:
        raise InputError(f"non-numeric head-track values ({err})", path=path) from err
    return clean_head_track(data[:, 0], data[:, 1:], source=str(path))


def write_head_track(path: str | Path, track: HeadTrack) -> None:
    """Write ``track`` as a head-track CSV or Parquet (by suffix), atomically, its times in the
    track's own clock."""
    import pandas as pd

    from headadapt_cli.atomic import HEAD_TRACK, atomic_file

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
