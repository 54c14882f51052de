"""The exit-code taxonomy: one exception class per documented exit code.

Every user-facing failure is raised as one of these so that the CLI can print exactly one line
(problem and fix) and exit with a code a shell script can branch on. Nothing else may decide an
exit code.
"""

from __future__ import annotations

from enum import IntEnum


class ExitCode(IntEnum):
    OK = 0
    DIFFERS = 1  # `diff` found differences / a checklist step failed
    USAGE = 2  # bad option, value, file or URL; nothing was sent to the vehicle
    NO_VEHICLE = 3  # nothing heard on the connection within --timeout
    REFUSED = 4  # rtlctl or the vehicle refused; the vehicle is as it was
    PILOT_TOOK_OVER = 5  # the pilot changed the mode with the sticks / pilot has control
    MODE_CHANGED = 6  # another mode change or a failsafe ended the return
    LINK_LOST = 7  # the link dropped and did not come back within --timeout
    TIMEOUT = 8  # the operation did not finish within --timeout
    UNSUPPORTED = 9  # rtlctl cannot do this command right on this autopilot; nothing was sent
    RECORD_INCOMPLETE = 10  # the return succeeded (touchdown) but --record stopped early
    OUTPUT_ERROR = 74  # EX_IOERR: stdout could not be written (closed, disk full, broken pipe
    #                    before the work); stderr says whether the work itself was done
    SIGNING = 11  # MAVLink signing: no key, or another key, for a signing vehicle; nothing sent
    INTERRUPTED = 130  # Ctrl-C: rtlctl stopped; the vehicle was not told anything
    HANGUP = 129  # SIGHUP (terminal closed): as Ctrl-C, 128 + 1 (base/stopsignals.py)
    TERMINATED = 143  # SIGTERM (`kill`): as Ctrl-C, 128 + 15


class RtlctlError(Exception):
    """Base class: `message` is the one line shown to the user; it names the problem and the fix."""

    exit_code: ExitCode = ExitCode.USAGE

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message


class UsageError(RtlctlError):
    exit_code = ExitCode.USAGE


class NoVehicleError(RtlctlError):
    exit_code = ExitCode.NO_VEHICLE


class RefusedError(RtlctlError):
    exit_code = ExitCode.REFUSED


class PilotTookOverError(RtlctlError):
    exit_code = ExitCode.PILOT_TOOK_OVER


class ModeChangedError(RtlctlError):
    exit_code = ExitCode.MODE_CHANGED


class LinkLostError(RtlctlError):
    exit_code = ExitCode.LINK_LOST


class TimeoutError_(RtlctlError):
    """Named with a trailing underscore so it never shadows the builtin `TimeoutError`."""

    exit_code = ExitCode.TIMEOUT


class OutputError(RtlctlError):
    """stdout cannot be written: the result could not be shown (EX_IOERR)."""

    exit_code = ExitCode.OUTPUT_ERROR


class UnsupportedAutopilotError(RtlctlError):
    """An autopilot (or a command on it) rtlctl does not fully support: refused before anything
    is sent, so nothing unsupported can ever be reported as configured."""

    exit_code = ExitCode.UNSUPPORTED


class SigningError(RtlctlError):
    """The vehicle signs its messages and rtlctl has no key, or another key, or none is asked
    for and the vehicle does not sign: nothing was written to it (exit 11)."""

    exit_code = ExitCode.SIGNING
