"""`lcprep` command line: a thin click layer over the library.

Each command lives in its own module (``lcprep/cli/<name>.py``) exposing ``command``; modules are
imported only when their command runs, so ``lcprep --help`` stays fast.
"""

from __future__ import annotations

import importlib

import click

from lcprep._version import __version__
from lcprep.clikit import run_cli
from lcprep.logs import options as log_options

# command name -> module under lcprep.cli
COMMANDS: dict[str, str] = {
    "synth": "synth",
    "info": "info",
    "build": "build",
    "verify": "verify",
    "stats": "stats",
    "export-mcap": "export_mcap",
    "preview": "preview",
    "push": "share",
    "pull": "share",
    "merge": "merge",
}

SHORT_HELP: dict[str, str] = {
    "synth": "Write synthetic PREVENTION drives.",
    "info": "Summarise a drive: frames, tracks, events, problems.",
    "build": "Build WebDataset shards of ROI clips, flow and labels.",
    "verify": "Recheck a dataset against its manifest and schemas.",
    "stats": "Print the class / split / scale table of a dataset.",
    "export-mcap": "Export a drive or dataset samples to MCAP for Foxglove.",
    "preview": "Write a PNG of one sample (contact sheet) or one drive frame.",
    "push": "Copy a built dataset to an object store or web server.",
    "pull": "Copy a dataset from a URL to a local folder.",
    "merge": "Join the manifests of a statically split build.",
}


class LazyGroup(click.Group):
    def list_commands(self, ctx: click.Context) -> list[str]:
        return [name for name in COMMANDS if self._module(name) is not None]

    def _module(self, name: str):
        try:
            return importlib.import_module(f"lcprep.cli.{COMMANDS[name]}")
        except ModuleNotFoundError as exc:
            if exc.name == f"lcprep.cli.{COMMANDS[name]}":
                return None
            raise

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in COMMANDS:
            return None
        module = self._module(name)
        if module is None:
            return None
        attr = "command" if COMMANDS[name] != "share" else name.replace("-", "_")
        cmd = getattr(module, attr)
        # `lcprep --help` lists these one-liners; click would otherwise cut each docstring's
        # first sentence with "..." at the terminal width.
        if cmd.short_help is None and name in SHORT_HELP:
            cmd.short_help = SHORT_HELP[name]
        return cmd


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="lcprep")
@log_options("lcprep")
def cli() -> None:
    """Turn PREVENTION drives into verified WebDataset shards of lane-change samples.

    \b
    Example:
      lcprep synth demo/drives
      lcprep info demo/drives/RECORD1/DRIVE1
      lcprep build demo/drives --out demo/shards --roi x3 --tte 20
    """


def main(argv: list[str] | None = None) -> None:
    """The ``lcprep`` entry point."""
    run_cli(cli, "lcprep", argv)
