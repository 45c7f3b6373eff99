"""`lctrain` command line: a thin click layer over the library, one module per command.

Each module under ``lctrain/cli/`` exposes ``command`` and imports torch only inside the command's
body. Modules are imported only when their command is asked for (as ``lcprep`` does), so
``lctrain --help`` and every ``lctrain CMD --help`` print without torch, and a run without torch
is one line naming the extra that brings it.
"""

from __future__ import annotations

import importlib

import click

from lcprep import __version__
from lcprep.clikit import run_cli
from lcprep.errors import needs_extra
from lcprep.logs import options as log_options

# command name -> module under lctrain.cli, in --help order
COMMANDS: dict[str, str] = {
    "fit": "fit",
    "eval": "evaluate",
    "grid": "grid",
    "predict": "predict",
    "anticipation": "anticipation",
    "export": "export",
}

SHORT_HELP: dict[str, str] = {
    "fit": "Train a model on a dataset.",
    "eval": "Evaluate a checkpoint on a split of a dataset.",
    "grid": "Train and tabulate the paper's Tables I and II.",
    "predict": "Predict every vehicle at every frame of drives.",
    "anticipation": "How early predictions anticipate lane changes.",
    "export": "Export a checkpoint's model to ONNX.",
}

# What the [train] extra brings (pyproject.toml); a command that finds one missing says so.
TRAIN_PACKAGES = ("torch", "safetensors", "pyarrow")


class LazyGroup(click.Group):
    def list_commands(self, ctx: click.Context) -> list[str]:
        return list(COMMANDS)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in COMMANDS:
            return None
        cmd = importlib.import_module(f"{__name__}.{COMMANDS[name]}").command
        cmd.short_help = cmd.short_help or SHORT_HELP[name]
        return cmd

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        # From the table above, so `lctrain --help` imports no command module.
        with formatter.section("Commands"):
            formatter.write_dl(list(SHORT_HELP.items()))

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except ModuleNotFoundError as exc:
            top = (exc.name or "").partition(".")[0]
            if top in TRAIN_PACKAGES:
                raise needs_extra(f"lctrain {ctx.invoked_subcommand or ''}".strip(), top, "train") from None
            raise


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="lctrain")
@log_options("lctrain")
def cli() -> None:
    """Train and evaluate the paper's lane-change models on lcprep shards.

    \b
    Example:
      lctrain fit demo/shards/roi-x3/tte-20 --model disjoint --epochs 2 --out runs/demo
      lctrain eval runs/demo/best.pt demo/shards/roi-x3/tte-20
      lctrain export runs/demo/best.pt --onnx runs/demo/model.onnx
      torchrun --nproc-per-node 2 -m lctrain fit demo/shards/roi-x3/tte-20 --out runs/ddp
    """


def main(argv: list[str] | None = None) -> None:
    """The ``lctrain`` entry point: user errors are one line and a non-zero exit, never a traceback."""
    run_cli(cli, "lctrain", argv)
