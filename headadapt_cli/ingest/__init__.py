"""Recorded logs -> demonstrations: sync, resample, filter, split (``headadapt ingest``).

Per log: one streaming pass gathers joint states, end-effector poses, gripper states, head poses
and tf (:mod:`headadapt_cli.logs.streams`); the head is put in the base frame
(:mod:`headadapt_cli.logs.head`); then the demonstrations are built on one clock. One job per
module, each importing only those above it in this list:

- :mod:`~headadapt_cli.ingest.options`: :class:`IngestOptions`, its defaults and checks, the
  TOML config (:func:`load_options`), ``--split`` ranges;
- :mod:`~headadapt_cli.ingest.source`: opening a log, the topic per role, the head source, the
  head samples of a topic or a tf frame;
- :mod:`~headadapt_cli.ingest.track`: a head track from a file or a log
  (:func:`read_head_track_any`, :func:`head_track_from_log`);
- :mod:`~headadapt_cli.ingest.demos`: arm choice, sync on one clock, gaps, the EMA, splitting,
  a ``--head-track`` aligned to the log's clock (:func:`demos_from_log`);
- :mod:`~headadapt_cli.ingest.driver`: many logs (in parallel processes) -> one demonstration
  set (:func:`ingest`, :class:`IngestResult`).

The names below are re-exported for callers outside the package.
"""

from headadapt_cli.ingest.demos import ArmStreams, LogReport, build_demonstrations, demos_from_log
from headadapt_cli.ingest.driver import DEFAULT_JOBS, IngestResult, ingest
from headadapt_cli.ingest.options import IngestOptions, load_options, parse_ranges
from headadapt_cli.ingest.source import default_task
from headadapt_cli.ingest.track import head_track_from_log, read_head_track_any

__all__ = ["DEFAULT_JOBS", "ArmStreams", "IngestOptions", "IngestResult", "LogReport",
           "build_demonstrations", "default_task", "demos_from_log", "head_track_from_log",
           "ingest", "load_options", "parse_ranges", "read_head_track_any"]
