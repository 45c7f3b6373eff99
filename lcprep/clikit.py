"""What the ``lcprep`` and ``lctrain`` command lines share: how a user error reaches the user.

Kept outside ``lcprep.cli`` so that lctrain uses it without importing lcprep's commands.
"""

from __future__ import annotations

import sys

import click

from lcprep.errors import ConfigError, LcprepError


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
            raise ConfigError(f"{option} {text}: expected ROI scales among x1, x2, x3, x4 (e.g. x3 or x1,x2), got {part.strip()!r}")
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
