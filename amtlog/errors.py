"""One error root, one exit-code table (documented in docs/exit-codes.md)."""

from __future__ import annotations

from enum import IntEnum


class ExitCode(IntEnum):
    """The exit codes of amtlog (docs/exit-codes.md; tests/test_docs.py checks the two agree)."""

    OK = 0
    CHECK_FAILED = 1  # report: a soft-start check failed
    USAGE = 2  # click's own code for a bad command line
    NOT_FOUND = 3  # an input file does not exist
    BAD_INPUT = 4  # an input file is unreadable: wrong format, empty, no usable rows
    CONFIG = 5  # bed / clutch TOML invalid: syntax, unknown key, bad value
    MISSING_CHANNEL = 6  # a required channel is absent from a recording
    FIT_FAILED = 7  # the data cannot support the fit that was asked for
    PARTIAL = 8  # several inputs: some were processed, some failed
    OUTPUT = 9  # an output cannot be written: its folder cannot be made, the disk is full
    INTERNAL = 70  # a bug: please report it (run with --debug for the traceback)


class AmtlogError(Exception):
    """Root of every error amtlog reports to a user; the message is the one line printed,
    and ``hint`` (optional, may be several lines) what to do about it, printed under it."""

    exit_code: ExitCode = ExitCode.INTERNAL

    def __init__(self, message: str, hint: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.hint = hint

    def lines(self) -> list[str]:
        """What a user sees: ``amtlog: error: MESSAGE`` and the hint's lines, indented."""
        out = [f"amtlog: error: {one_line(self.message)}"]
        if self.hint:
            out += ["  " + line for line in self.hint.splitlines()]
        return out


class InputNotFound(AmtlogError):
    """An input file or folder does not exist (exit 3)."""

    exit_code = ExitCode.NOT_FOUND


class BadInput(AmtlogError):
    """An input is unreadable or is not what was asked for (exit 4)."""

    exit_code = ExitCode.BAD_INPUT


class ConfigError(AmtlogError):
    """A bed or clutch TOML file is invalid (exit 5)."""

    exit_code = ExitCode.CONFIG


class MissingChannel(AmtlogError):
    """A required channel is not in a recording (exit 6)."""

    exit_code = ExitCode.MISSING_CHANNEL


class FitError(AmtlogError):
    """The data cannot support the fit asked for (exit 7)."""

    exit_code = ExitCode.FIT_FAILED


class OutputError(AmtlogError):
    """An output cannot be written (exit 9)."""

    exit_code = ExitCode.OUTPUT


MAX_MESSAGE_CHARS = 1000


def one_line(message: str) -> str:
    """``message`` as the one line amtlog prints: control characters (a newline in a topic
    name, a polars error's second line) escaped, and at most MAX_MESSAGE_CHARS long."""
    if message.isprintable() and len(message) <= MAX_MESSAGE_CHARS:
        return message
    text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in message)
    if len(text) > MAX_MESSAGE_CHARS:
        text = text[: MAX_MESSAGE_CHARS - 3] + "..."
    return text


def output_error(path: object, exc: OSError) -> OutputError:
    """The one line for an output that cannot be written."""
    return OutputError(f"{path}: cannot write: {exc.strerror or exc}")
