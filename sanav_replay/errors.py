"""The project's exceptions: one root, subclasses that say what is wrong and what to do.

Every error carries the process exit code the CLI uses for it:
0 ok, 1 a check failed, 2 usage error, 3 bad or damaged input, 130 interrupted. How a run
ended (goal, a fault, Ctrl-C) has its own codes: :mod:`sanav_replay.run_end`.
"""

from __future__ import annotations

EXIT_OK = 0
EXIT_CHECK_FAILED = 1
EXIT_USAGE = 2
EXIT_BAD_INPUT = 3
EXIT_INTERRUPTED = 130
"""Ctrl-C (SIGINT) or SIGTERM, as a shell reports a process killed by SIGINT (128 + 2)."""


class SanavError(Exception):
    """Root of all sanav-replay errors. ``str(err)`` is one line: what is wrong, what to do."""

    exit_code: int = EXIT_BAD_INPUT

    def __init__(self, what: str, *, hint: str = "") -> None:
        self.what = what
        self.hint = hint
        super().__init__(f"{what}: {hint}" if hint else what)


class UsageError(SanavError):
    """The command line or a parameter override is wrong."""

    exit_code = EXIT_USAGE


class ConfigError(UsageError):
    """A parameter name or value is not valid."""


class BadInputError(SanavError):
    """An input file (log, image, calibration, scenario) is missing, unreadable or damaged."""

    exit_code = EXIT_BAD_INPUT


class NotMcapError(BadInputError):
    """The file is not an MCAP file at all."""


class TruncatedLogError(BadInputError):
    """The log ends early (a killed recording) and holds nothing usable."""


class CorruptLogError(BadInputError):
    """The log's bytes are damaged (bad CRC, bad record lengths)."""


class SchemaError(CorruptLogError, ValueError):
    """A message schema does not parse, contains itself, or is beyond a limit of
    :mod:`sanav_replay.limits` (also a ValueError, as the codec's other schema errors)."""


class DecodeBudgetError(CorruptLogError, ValueError):
    """Decoding one message would visit more elements than its payload size allows."""


class MissingTopicError(BadInputError):
    """A topic the operation needs is not in the log."""


class ImageSizeError(BadInputError):
    """An image does not have the size the calibration or the camera expects."""


class UndecodableFrame(ImageSizeError):
    """A frame's JPEG data cannot be decoded (raised when the frame is first read)."""


class CalibrationError(BadInputError):
    """Calibration could not be computed or loaded."""


class ScenarioError(BadInputError):
    """A scenario file is missing or invalid."""


class NoPathError(SanavError):
    """No feasible path exists for the robot; the message names the reason."""

    exit_code = EXIT_CHECK_FAILED


class CheckFailedError(SanavError):
    """A regression check found results outside their tolerances."""

    exit_code = EXIT_CHECK_FAILED


class RecorderError(SanavError):
    """Recording stopped because of an I/O problem (disk full, unwritable path)."""

    exit_code = EXIT_BAD_INPUT


class OutputExistsError(UsageError):
    """An output file exists and ``--force`` was not given (the file is kept)."""


class OutputBusyError(UsageError):
    """An output file is being written by another running process (it holds the file's lock)."""


class WheelsError(SanavError):
    """The wheel motors cannot be reached or refused a command (missing servo, wrong model)."""

    exit_code = EXIT_BAD_INPUT


class BusWatchdogError(WheelsError):
    """A servo's Protocol 2.0 Bus Watchdog fired while the robot was driving."""
