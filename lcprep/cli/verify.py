"""`lcprep verify DIR|URL`: recheck datasets against their manifests and schemas."""

from __future__ import annotations

import click

from lcprep.clikit import MAX_COUNT, IntIn
from lcprep.errors import ConfigError, IntegrityError


@click.command(name="verify")
@click.argument("location")
@click.option("--max-problems", default=100, show_default=True, type=IntIn(1, MAX_COUNT),
              help="Print at most this many problems (all are counted).")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Progress bar on stderr.")
@click.option("--cache", type=click.Path(file_okay=False), default=None,
              help="For a URL: keep the fetched copy here (reused next time); default a temporary folder.")
def command(location: str, max_problems: int, progress: bool, cache: str | None) -> None:
    """Recheck every shard's size, sha256 and sample count, every sample against the schema, and
    that no stray or leftover file sits beside the shards. LOCATION is a build root (every dataset
    under it is checked) or one dataset folder; an fsspec URL works too. Exit 0 only when clean;
    1 for a build root whose build did not finish (no build.json, a .work/ left, or a dataset
    build.json lists without its manifest), with the --resume command that completes it; 2 for
    damage.

    \b
    Example:
      lcprep verify demo/shards
      lcprep verify demo/shards/roi-x3/tte-20
      lcprep verify demo/shards/roi-x3/tte-20/manifest.json     # the same
      lcprep verify s3://my-bucket/lanechange/v1 --cache /tmp/lc-cache
    """
    from lcprep.datasets.verify import verify

    report = verify(_folder_of(location), progress=progress, cache=cache)
    for warning in report.warnings:
        click.echo(warning, err=True)
    for finding in report.findings[:max_problems]:
        click.echo(str(finding))
    if len(report.findings) > max_problems:
        click.echo(f"... and {len(report.findings) - max_problems} more problem(s)")
    if report.findings:
        raise IntegrityError(report.summary())
    if report.incomplete:
        # Not damage (exit 2): a build that has not finished; the resume finishes it.
        click.echo(f"lcprep: error: {location}: an incomplete build: {'; '.join(report.incomplete)}; "
                   f"complete it with: {report.resume}", err=True)
        raise SystemExit(1)
    click.echo(report.summary())


def _folder_of(location: str) -> str:
    """A dataset's manifest.json or a root's build.json stands for its folder; any other file is
    one line saying what to pass."""
    import os

    stripped = location.rstrip("/")
    name = stripped.rsplit("/", 1)[-1]
    if name in ("manifest.json", "build.json"):
        return stripped[: -len(name)].rstrip("/") or "."
    if "://" not in location and os.path.isfile(location):
        raise ConfigError(f"{location}: a file; pass the dataset folder (the one holding manifest.json), "
                          f"its manifest.json, or a build root")
    return location
