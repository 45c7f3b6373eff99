"""`lctrain` command line: a thin click layer over the library, one module per command.

Each module under ``lctrain/cli/`` exposes ``command``; torch is imported only inside a command's
body, so ``lctrain --help`` stays fast.
"""

from __future__ import annotations

import importlib

import click

from lcprep._version import __version__
from lcprep.clikit import run_cli
from lcprep.logs import options as log_options

# modules under lctrain.cli, one command each, in --help order
COMMANDS: tuple[str, ...] = ("fit", "evaluate", "grid", "predict", "anticipation")


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="lctrain")
@log_options("lctrain")
def cli() -> None:
    """Train and evaluate the paper's lane-change models on lcprep shards.

    \b
    Example:
      lctrain fit demo/shards/roi-x3/tte-20 --model disjoint --epochs 2 --out runs/demo
      lctrain eval runs/demo/best.pt demo/shards/roi-x3/tte-20
      torchrun --nproc-per-node 2 -m lctrain fit demo/shards/roi-x3/tte-20 --out runs/ddp
    """


for _name in COMMANDS:
    cli.add_command(importlib.import_module(f"{__name__}.{_name}").command)


def main(argv: list[str] | None = None) -> None:
    """The ``lctrain`` entry point: user errors are one line and a non-zero exit, never a traceback."""
    run_cli(cli, "lctrain", argv)
