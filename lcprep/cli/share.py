"""`lcprep push` and `lcprep pull`: thin click layer over lcprep.datasets.share."""

from __future__ import annotations

import click

from lcprep.clikit import OutPath

EXAMPLES_PUSH = """
\b
Examples:
  lcprep push demo/shards s3://my-bucket/lanechange/v1
  AWS_ENDPOINT_URL=http://minio:9000 lcprep push demo/shards s3://team/lc
  lcprep push demo/shards/roi-x3/tte-20 /mnt/nfs/datasets/roi-x3-tte-20
"""

EXAMPLES_PULL = """
\b
Examples:
  lcprep pull s3://my-bucket/lanechange/v1 data/lc
  lcprep pull https://example.org/lc/roi-x3/tte-20 data/roi-x3-tte-20
"""


def _summary(verb: str, report) -> str:
    mib = report.bytes_copied / (1 << 20)
    return f"{verb} {len(report.copied)} files ({mib:.1f} MiB), {len(report.skipped)} already in place"


@click.command("push", help="Copy a built dataset (a build root or one dataset folder) to URL.\n\n"
               "Files already at URL with the right size and sha256 are skipped, so an interrupted "
               "push resumes; the manifest is written last.\n" + EXAMPLES_PUSH)
@click.argument("out", type=click.Path(exists=True, file_okay=False))
@click.argument("url")
@click.option("--quiet", "-q", is_flag=True, help="No progress bar, no summary.")
def push(out: str, url: str, quiet: bool) -> None:
    from lcprep.datasets.share import push as do_push

    report = do_push(out, url, progress=not quiet)
    if not quiet:
        click.echo(_summary("pushed", report))


@click.command("pull", help="Copy a dataset (a build root or one dataset folder) from URL to DIR.\n\n"
               "URL is s3://, gs://, http(s)://, file:// or a path. The manifest is read first, then "
               "each file it lists is fetched and its sha256 checked; files already in DIR with the "
               "right size and sha256 are skipped.\n" + EXAMPLES_PULL)
@click.argument("url")
@click.argument("dir", type=OutPath())
@click.option("--quiet", "-q", is_flag=True, help="No progress bar, no summary.")
def pull(url: str, dir: str, quiet: bool) -> None:
    from lcprep.datasets.share import pull as do_pull

    report = do_pull(url, dir, progress=not quiet)
    if not quiet:
        click.echo(_summary("pulled", report))
