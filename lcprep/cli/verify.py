"""`lcprep verify DIR|URL`: recheck datasets against their manifests and schemas."""

from __future__ import annotations

import click

from lcprep.errors import IntegrityError


@click.command(name="verify")
@click.argument("location")
@click.option("--max-problems", default=100, show_default=True, type=click.IntRange(min=1),
              help="Print at most this many problems (all are counted).")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Progress bar on stderr.")
@click.option("--cache", type=click.Path(file_okay=False), default=None,
              help="For a URL: keep the fetched copy here (reused next time); default a temporary folder.")
def command(location: str, max_problems: int, progress: bool, cache: str | None) -> None:
    """Recheck every shard's size, sha256 and sample count, every sample against the schema, and
    that no stray or leftover file sits beside the shards. LOCATION is a build root (every dataset
    under it is checked) or one dataset folder; an fsspec URL works too. Exit 0 only when clean.

    \b
    Example:
      lcprep verify demo/shards
      lcprep verify demo/shards/roi-x3/tte-20
      lcprep verify s3://my-bucket/lanechange/v1 --cache /tmp/lc-cache
    """
    from lcprep.datasets.verify import verify

    report = verify(location, progress=progress, cache=cache)
    for warning in report.warnings:
        click.echo(warning, err=True)
    for finding in report.findings[:max_problems]:
        click.echo(str(finding))
    if len(report.findings) > max_problems:
        click.echo(f"... and {len(report.findings) - max_problems} more problem(s)")
    if not report.ok:
        raise IntegrityError(report.summary())
    click.echo(report.summary())
