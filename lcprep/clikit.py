"""What the ``lcprep`` and ``lctrain`` command lines share: how a user error reaches the user, and
the option types every numeric option and every ``--out`` uses.

Kept outside ``lcprep.cli`` so that lctrain uses it without importing lcprep's commands.
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

import click

# The bounds of a build's config are the command lines' bounds too: re-exported for the commands.
from lcprep.config import MAX_HORIZON as MAX_HORIZON
from lcprep.config import MAX_OFFSET as MAX_OFFSET
from lcprep.config import MAX_SIZE as MAX_SIZE
from lcprep.config import MAX_TTE as MAX_TTE
from lcprep.errors import ConfigError, LcprepError

# Upper bounds of both command lines (those of a build's config live with BuildConfig): far above
# any real use, low enough that a typo cannot ask for terabytes or 10^20 iterations.
MAX_FRAME = 100_000_000  # a frame number (a 10 Hz drive of 115 days)
MAX_COUNT = 1_000_000  # epochs, samples, batches, shards, columns, ...
MAX_WORKERS = 1_024  # processes or threads
MAX_SEED = 2**32 - 1  # numpy's seed range
MAX_BYTES = 1 << 40


class FloatIn(click.FloatRange):
    """A finite float within the range: NaN and inf are refused (click's FloatRange lets both
    through every bound, since every comparison with NaN is false)."""

    def convert(self, value, param, ctx) -> float:
        number = click.FLOAT.convert(value, param, ctx)
        if not math.isfinite(number):
            self.fail(f"{value!r} is not a finite number", param, ctx)
        return super().convert(number, param, ctx)


class IntIn(click.IntRange):
    """An integer within a closed range; both bounds are required, so that no integer option is
    unbounded (``--tte 99999999999999999999``)."""

    def __init__(self, min: int, max: int):
        super().__init__(min, max)


def is_url(location: str) -> bool:
    return "://" in location or location.startswith("pipe:")


def out_problem(path: str, *, folder: bool = True) -> str | None:
    """Why ``path`` cannot become the output folder (``folder``) or file, before any work: it is
    a file (a folder), or a folder (a file), or a path under a file. None when it can; URLs are
    left to the store."""
    if is_url(path):
        return None
    p = Path(path)
    if p.exists():
        if folder and not p.is_dir():
            return f"{path} is a file, not a folder"
        if not folder and p.is_dir():
            return f"{path} is a folder, not a file"
    for parent in p.absolute().parents:
        if parent.exists():
            if not parent.is_dir():
                return f"{path} lies under {parent}, which is a file"
            break
    return None


class OutPath(click.ParamType):
    """Where a command writes (``--out``): checked before any work, so that a file, a folder or a
    path under a file is one line and exit 2 rather than an errno after the work."""

    name = "PATH"

    def __init__(self, folder: bool = True, path_type: type = str):
        self.folder, self.path_type = folder, path_type

    def convert(self, value, param, ctx):
        text = os.fspath(value)
        problem = out_problem(text, folder=self.folder)
        if problem:
            self.fail(problem, param, ctx)
        return self.path_type(text)


def run_cli(group: click.Group, prog_name: str, argv: list[str] | None = None) -> None:
    """Run a click group so that user errors become one line on stderr and a non-zero exit.

    LcprepError -> its exit code (2), OSError -> 1, interrupt -> 130; never a traceback. click's
    usage errors (a bad option value, a missing argument) get the same ``PROG: error: ...`` line.
    Shared by the ``lcprep`` and ``lctrain`` entry points.
    """
    try:
        rv = group.main(args=argv, prog_name=prog_name, standalone_mode=False)
    except click.exceptions.Abort:
        click.echo(f"{prog_name}: aborted", err=True)
        sys.exit(130)
    except click.UsageError as exc:
        # Same one-line form as lcprep's own errors, with where to read more.
        hint = f" (see '{exc.ctx.command_path} --help')" if exc.ctx is not None else ""
        click.echo(f"{prog_name}: error: {exc.format_message()}{hint}", err=True)
        sys.exit(exc.exit_code)
    except click.ClickException as exc:
        click.echo(f"{prog_name}: error: {exc.format_message()}", err=True)
        sys.exit(exc.exit_code)
    except LcprepError as exc:
        click.echo(f"{prog_name}: error: {exc}", err=True)
        sys.exit(exc.exit_code)
    except KeyboardInterrupt:
        click.echo(f"{prog_name}: interrupted", err=True)
        sys.exit(130)
    except OSError as exc:
        click.echo(f"{prog_name}: error: {exc}", err=True)
        sys.exit(1)
    if isinstance(rv, int) and rv:
        sys.exit(rv)


# -- the one --roi syntax of both command lines ---------------------------------------------------
ROI_SCALES = (1, 2, 3, 4)  # the paper's ROI enlargement factors, as lcprep build cuts them


def parse_roi(text: str, option: str = "--roi") -> tuple[int, ...]:
    """``x3`` -> (3,), ``x1,x2,x3,x4`` -> (1, 2, 3, 4): the scales as the dataset folders name them
    (``roi-x3``). A bare number (``3``) or a scale outside x1..x4 is one ConfigError line, in every
    command alike."""
    scales = []
    for part in str(text).split(","):
        p = part.strip().lower()
        if p.isdigit():
            raise ConfigError(f"{option} {text}: write the scale as x{p}, as the dataset folders name it (roi-x{p})")
        k = p.removeprefix("x")
        if not (p.startswith("x") and k.isdigit() and int(k) in ROI_SCALES):
            raise ConfigError(f"{option} {text}: expected ROI scales among x1, x2, x3, x4 (e.g. x3 or x1,x2), got "
                              f"{part.strip()!r}")
        scales.append(int(k))
    return tuple(scales)


class RoiOption(click.ParamType):
    """A click type for ``--roi``: one scale (``x3`` -> 3), or with ``multiple`` a comma list."""

    name = "xK"

    def __init__(self, multiple: bool = False):
        self.multiple = multiple
        if multiple:
            self.name = "xK,xK,..."

    def convert(self, value, param, ctx):
        if isinstance(value, int | tuple):
            return value
        option = param.opts[0] if param is not None and param.opts else "--roi"
        try:
            scales = parse_roi(value, option)
        except ConfigError as exc:
            self.fail(str(exc).removeprefix(f"{option} "), param, ctx)
        if not self.multiple and len(scales) != 1:
            self.fail(f"{value!r}: one ROI scale, like x3", param, ctx)
        return scales if self.multiple else scales[0]
