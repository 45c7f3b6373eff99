"""Errors that the CLI turns into one line and a non-zero exit."""

from __future__ import annotations

from pathlib import Path


class LcprepError(Exception):
    """Base of every error a user can cause (bad input, bad config). The CLI prints it, exits 2."""

    exit_code = 2


class FormatError(LcprepError):
    """A file does not follow its format. Always names file, 1-based line, the text, what was expected."""

    def __init__(self, path: str | Path, line: int | None, text: str, expected: str):
        self.path = str(path)
        self.line = line
        self.text = text
        self.expected = expected
        where = f"{self.path}:{line}" if line is not None else self.path
        shown = text if len(text) <= 120 else text[:117] + "..."
        super().__init__(f"{where}: expected {expected}, got {shown!r}")


class MissingInputError(LcprepError):
    """A file or folder the command needs is not there."""


class VideoError(LcprepError):
    """A video cannot be opened, or a frame cannot be decoded (names the frame index)."""


class ConfigError(LcprepError):
    """An option or combination of options is invalid."""


class IntegrityError(LcprepError):
    """A dataset does not match its manifest (checksum, count, schema)."""


class DriveError(LcprepError):
    """A drive's files parse, but contradict each other (``lcprep info`` lists it as an error)."""


class OutputError(LcprepError):
    """An output cannot be written (disk full, quota, read-only): names the file."""


def needs_extra(what: str, package: str, extra: str) -> ConfigError:
    """The one-line error for a missing optional package: what needs it and the extra that brings it."""
    from ._version import __version__

    return ConfigError(
        f"{what} needs {package}, which the [{extra}] extra installs: pip install -e '.[{extra}]' in a clone "
        f"of the project, or pip install 'dist/lcprep-{__version__}-py3-none-any.whl[{extra}]' (README: Installing)"
    )


def shown(values, most: int = 8) -> str:
    """A list for a one-line error: its first ``most`` values (each cut to 40 characters), and
    how many more, so that a hostile or huge list cannot flood the line."""
    values = list(values)
    items = ", ".join(repr(v)[:40] if isinstance(v, str) else str(v)[:40] for v in values[:most])
    more = f", ... ({len(values) - most} more)" if len(values) > most else ""
    return f"[{items}{more}]"

