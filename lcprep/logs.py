"""Diagnostics through Python ``logging``: library code logs to ``lcprep.*`` / ``lctrain.*``
loggers and never configures logging itself, so a program that imports lcprep or lctrain routes
or silences the messages as it likes (unconfigured, Python shows warnings and errors on stderr).
Only the command lines call :func:`configure`.
"""

from __future__ import annotations

import logging
import sys

import click

LEVELS = ("debug", "info", "warning", "error")
PACKAGES = ("lcprep", "lctrain")


class _CliFormatter(logging.Formatter):
    """Info as the plain message (what the commands always printed), anything else prefixed
    ``PROG: warning:`` like the CLI's one-line errors; debug lines name their module."""

    def __init__(self, prog: str):
        super().__init__()
        self.prog = prog

    def format(self, record: logging.LogRecord) -> str:
        msg = record.getMessage()
        if record.levelno == logging.INFO:
            return msg
        if record.levelno < logging.INFO:
            return f"{self.prog}: debug: {record.name}: {msg}"
        return f"{self.prog}: {record.levelname.lower()}: {msg}"


class _TqdmHandler(logging.StreamHandler):
    """Writes through tqdm so that a message does not break a progress bar on the terminal."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            from tqdm import tqdm

            tqdm.write(self.format(record), file=sys.stderr)
        except Exception:  # logging must never raise into the caller
            self.handleError(record)


def level_of(verbose: int, log_level: str | None) -> int:
    """--log-level wins; else -v is debug; else info."""
    if log_level:
        return getattr(logging, log_level.upper())
    return logging.DEBUG if verbose else logging.INFO


def configure(prog: str, level: int) -> None:
    """Send the lcprep and lctrain loggers' records at ``level`` and above to stderr, once."""
    handler = _TqdmHandler()
    handler.setFormatter(_CliFormatter(prog))
    for name in PACKAGES:
        logger = logging.getLogger(name)
        for h in [h for h in logger.handlers if isinstance(h, _TqdmHandler)]:
            logger.removeHandler(h)
        logger.addHandler(handler)
        logger.setLevel(level)


def options(prog: str):
    """The group options ``-v/--verbose`` and ``--log-level`` of ``lcprep`` and ``lctrain``."""

    def callback(ctx: click.Context, param: click.Parameter, value):
        ctx.ensure_object(dict)[param.name] = value
        o = ctx.obj
        if "verbose" in o and "log_level" in o:
            configure(prog, level_of(o["verbose"], o["log_level"]))
        return value

    def decorate(f):
        f = click.option("--log-level", type=click.Choice(LEVELS, case_sensitive=False), default=None,
                         expose_value=False, callback=callback, is_eager=False,
                         help="Diagnostics shown on stderr: debug, info (default), warning or error.")(f)
        f = click.option("-v", "--verbose", count=True, expose_value=False, callback=callback,
                         help="Show debug diagnostics (same as --log-level debug).")(f)
        return f

    return decorate

