"""`lcprep stats DIR|URL`: the class / split / scale / TTE table of built datasets."""

from __future__ import annotations

import json

import click


@click.command(name="stats")
@click.argument("location")
@click.option("--json", "as_json", is_flag=True, help="Print the records as JSON instead of a table.")
def command(location: str, as_json: bool) -> None:
    """One row per (ROI scale, TTE) dataset: samples per split and class, total, skipped windows
    per reason. LOCATION is a build root or one dataset folder (read from the manifests only).

    \b
    Example:
      lcprep stats demo/shards
      lcprep stats demo/shards --json
    """
    from lcprep.datasets.stats import collect, format_table

    records = collect(location)
    if as_json:
        click.echo(json.dumps(records, indent=2, sort_keys=True))
    else:
        click.echo(format_table(records))
