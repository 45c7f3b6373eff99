"""What the ``lcprep`` and ``lctrain`` command lines share: how a user error reaches the user.

Kept outside ``lcprep.cli`` so that lctrain uses it without importing lcprep's commands.
"""

from __future__ import annotations

import sys

import click

from lcprep.errors import LcprepError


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
