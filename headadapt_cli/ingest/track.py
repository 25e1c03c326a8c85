"""Reading a head track from a file or a log (``--head-track`` of ``ingest`` and ``adapt``,
the head track and truth of a run's report).

A CSV or Parquet file is read by :func:`headadapt_cli.headtrack.read_head_track`; any other
path is a log that ``ingest`` reads, whose head poses (source, topic, frames as the ingest
options say) become the track, raw and in the log's clock (:func:`head_track_from_log`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from headadapt_cli.errors import InputError
from headadapt_cli.headtrack import is_track_file, read_head_track, validate_track_values
from headadapt_cli.ingest.options import load_options
from headadapt_cli.ingest.source import clean_head, read_log
from headadapt_cli.model import HeadTrack


def read_head_track_any(path: str | Path, **log_options: Any) -> HeadTrack:
    """Read a head-track CSV or Parquet file, or a log that ``ingest`` reads (``log_options``:
    :class:`~headadapt_cli.ingest.options.IngestOptions` fields, e.g. ``head_topic``; ``None``
    values are left at their defaults)."""
    path = Path(path)
    if not path.exists():
        raise InputError("no such head-track file", path=path)
    if is_track_file(path):
        return read_head_track(path)
    options = {k: v for k, v in log_options.items() if v is not None}
    track = head_track_from_log(path, **options)
    validate_track_values(track.t_s, track.T_base_head, track.source, time_unit=False)
    return track


def head_track_from_log(path: str | Path, **options: Any) -> HeadTrack:
    """The raw head track of a log: ``T_base_head`` at the head's stamps, unfiltered, with NaN
    rows for invalid detections; in the log's clock (``t_origin_ns`` the first sample's stamp).

    ``options``: any :class:`~headadapt_cli.ingest.options.IngestOptions` field
    (``head_source``, ``head_topic``, ``head_frame``, ``base_frame``, ``extrinsics``, ``clock``,
    ``salvage``, ``topics`` …).
    """
    path = Path(path)
    data = read_log(path, load_options(**options), head=True, arm=False, progress=None)
    assert data.head is not None  # read with head=True
    t_ns, T, counts = clean_head(data.head, path)
    return HeadTrack(t_s=(t_ns - t_ns[0]) * 1e-9, T_base_head=T, source=str(path),
                     counts=counts, t_origin_ns=int(t_ns[0]))
