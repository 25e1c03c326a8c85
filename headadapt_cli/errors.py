"""The error hierarchy and its exit codes.

Every error a user can cause is a :class:`HeadadaptError`; the command line prints its message on
one line and exits with ``exit_code``. Anything else is a bug and gets a traceback.

Exit codes: 1 bad input, 2 usage, 3 unreachable waypoints, 4 a report check failed, 5 the
trajectory would come too close to the person or too fast near the face, 6 some jobs of a batch
failed; 130 and 143 when SIGINT or SIGTERM stopped the run (:class:`Interrupted`, 128 + the
signal's number).
"""

from __future__ import annotations

import signal

EXIT_BAD_INPUT = 1
EXIT_USAGE = 2
EXIT_UNREACHABLE = 3
EXIT_CHECK_FAILED = 4
EXIT_JOBS_FAILED = 6
EXIT_PERSON = 5


class HeadadaptError(Exception):
    """A problem with what the user gave us; ``str(err)`` is the one-line message."""

    exit_code = EXIT_BAD_INPUT

    def __init__(self, message: str, *, path: object | None = None, topic: str | None = None,
                 time_s: float | None = None) -> None:
        self.path = None if path is None else str(path)
        self.topic = topic
        self.time_s = time_s
        parts = []
        if self.path is not None:
            parts.append(self.path)
        if topic is not None:
            parts.append(f"topic {topic}")
        if time_s is not None:
            parts.append(f"t={time_s:.3f} s")
        prefix = ": ".join(parts)
        super().__init__(f"{prefix}: {message}" if prefix else message)


class InputError(HeadadaptError):
    """An input file is unreadable, of the wrong kind or content (exit 1)."""


class SchemaError(InputError):
    """A headadapt file of another schema version, or corrupted (exit 1)."""


class UsageError(HeadadaptError):
    """Options that do not fit together, an output that exists, ... (exit 2).

    A value outside its range (:func:`headadapt_cli.ranges.check_fields`) also names the
    ``field``, its ``value`` and the ``problem``, for callers to rephrase; None otherwise."""

    exit_code = EXIT_USAGE
    field: str | None = None
    value: object = None
    problem: str | None = None


class UnreachableError(HeadadaptError):
    """Waypoints that inverse kinematics could not reach within tolerance (exit 3)."""

    exit_code = EXIT_UNREACHABLE


class PersonContactError(HeadadaptError):
    """The adapted trajectory enters the person's keep-out margin or exceeds the near-face speed
    cap (exit 5); nothing is written unless the user allows it."""

    exit_code = EXIT_PERSON


class Interrupted(BaseException):
    """SIGINT or SIGTERM arrived: unwinds like ``KeyboardInterrupt`` (so ``finally`` blocks remove
    temporary outputs and locks, and ``except Exception`` does not swallow it); exit 128 + signal.
    """

    def __init__(self, signum: int) -> None:
        self.signum = signum
        self.exit_code = 128 + signum
        super().__init__(f"interrupted by {signal.Signals(signum).name}; unfinished outputs "
                         "were removed")
