"""Many logs -> one demonstration set: :func:`ingest` reads each log (in parallel processes
with ``jobs`` > 1), each with its ``--head-track`` if given, and writes the set only when every
log succeeded; :class:`IngestResult` holds the demonstrations and one report per log."""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from headadapt_cli.errors import UsageError
from headadapt_cli.ingest.demos import LogReport, demos_from_log
from headadapt_cli.ingest.options import IngestOptions
from headadapt_cli.ingest.source import log_stem
from headadapt_cli.ingest.track import read_head_track_any
from headadapt_cli.model import Demonstration, HeadTrack

log = logging.getLogger(__name__)

#: logs read at once (``--jobs``)
DEFAULT_JOBS = 1


@dataclass(frozen=True)
class IngestResult:
    """Demonstrations of all logs and one report per log."""

    output: str
    demos: list[Demonstration]
    reports: list[LogReport]

    def summary(self) -> dict[str, Any]:
        """The JSON summary: demonstrations, per-log reports, all warnings, counts."""
        return {
            "output": self.output,
            "demos": [{"name": d.name, "task": d.task, "arm": d.arm, "source": d.source,
                       "samples": len(d.t_s), "duration_s": round(d.duration_s, 6)}
                      for d in self.demos],
            "logs": [r.to_dict() for r in self.reports],
            "warnings": [f"{r.path}: {w}" for r in self.reports for w in r.warnings],
            "counts": {"logs": len(self.reports), "demos": len(self.demos),
                       "samples": int(sum(len(d.t_s) for d in self.demos))},
        }


def _unique_names(paths: Sequence[Path]) -> list[str]:
    names = [log_stem(p) for p in paths]
    out = []
    for i, n in enumerate(names):
        if names.count(n) > 1:
            n = f"{n}_{names[:i + 1].count(n)}"
        out.append(n)
    return out


def _one(args: tuple) -> tuple[list[Demonstration], LogReport]:
    path, options, track_path, name = args
    track = _head_track(track_path, options) if track_path else None
    return demos_from_log(path, options, head_track=track, name=name)


def _head_track(path: str | Path, options: IngestOptions) -> HeadTrack:
    """A ``--head-track`` file; a log is read with the head options (topic, source, tf, ...)."""
    return read_head_track_any(path, **options.head_log_options())


def ingest(paths: Sequence[str | Path], output: str | Path, options: IngestOptions, *,
           head_tracks: Sequence[str | Path] = (), jobs: int | None = None, force: bool = False,
           progress: Callable[[int, float], None] | None = None) -> IngestResult:
    """Ingest ``paths`` into the demonstration set ``output`` (written only when every log
    succeeded). ``head_tracks``: one per log, or one for a single log. ``jobs``: logs read in
    parallel processes (``None``: ``DEFAULT_JOBS``). ``progress(log_index, fraction)``."""
    from headadapt_cli.atomic import claim_output
    from headadapt_cli.model import DEMOSET, write_demoset

    output = Path(output)
    log_paths = [Path(p) for p in paths]
    if not log_paths:
        raise UsageError("no log given")
    jobs = DEFAULT_JOBS if jobs is None else jobs
    if jobs < 1:
        raise UsageError("--jobs must be at least 1")
    if head_tracks and len(head_tracks) != len(log_paths):
        raise UsageError(f"{len(head_tracks)} --head-track file(s) for {len(log_paths)} log(s): "
                         "give one per log, in the same order")
    claim_output(output, kind=DEMOSET, force=force, inputs=[*log_paths, *head_tracks])
    names = _unique_names(log_paths)
    tracks: list[str | Path | None] = list(head_tracks) or [None] * len(log_paths)
    work = [(p, options, t, n) for p, t, n in zip(log_paths, tracks, names)]
    results: list[tuple[list[Demonstration], LogReport]] = []
    if jobs == 1 or len(log_paths) == 1:
        for i, (p, opts, t, n) in enumerate(work):
            cb = None if progress is None else (lambda f, i=i: progress(i, f))
            track = _head_track(t, opts) if t else None
            results.append(demos_from_log(p, opts, head_track=track, name=n, progress=cb))
    else:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=min(jobs, len(log_paths))) as pool:
            for i, res in enumerate(pool.map(_one, work)):
                results.append(res)
                if progress is not None:
                    progress(i, 1.0)
    demos = [d for ds, _ in results for d in ds]
    reports = [r for _, r in results]
    settings = {"ingest": options.to_dict(), "logs": [str(p) for p in log_paths],
                "head_tracks": [str(t) for t in head_tracks],
                "head_alignment": [r.head_alignment for r in reports]}
    write_demoset(output, demos, settings)
    log.info("wrote %s: %d demonstration(s) from %d log(s)", output, len(demos), len(reports))
    return IngestResult(str(output), demos, reports)
