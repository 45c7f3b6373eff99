"""`lctrain grid`: every cell of the paper's Tables I and II that a build root allows."""

from __future__ import annotations

import click

from lcprep.clikit import MAX_HORIZON, IntIn, OutPath
from lctrain import MODELS

from .fit import config_kwargs, options_kwargs, training_options
from .options import ChoiceList, IntList

DEFAULT_MODELS = "disjoint,multiplier,trajectory"


@click.command("grid", short_help="Train and tabulate the paper's Tables I and II.")
@click.argument("build_root")
@click.option("--out", required=True, type=OutPath(),
              help="RUNS folder: one run per cell (RUNS/<model>/roi-x3/tte-20/h20/seed0), tables.")
@click.option("--models", type=ChoiceList(MODELS), default=DEFAULT_MODELS, show_default=True,
              help="Models to train per cell (trajectory: the box-trajectory baseline).")
@click.option("--horizons", type=IntList(2, MAX_HORIZON), default="20,30,40", show_default=True,
              help="Observation horizons of Table I; Table II uses the shortest.")
@click.option("--seeds", type=IntIn(1, 100), default=1, show_default=True, help="Seeds 0..N-1 per cell.")
@click.option("--engine", type=click.Choice(["local", "ray"]), default="local", show_default=True,
              help="local: cells one after another here; ray: one Ray task per cell (1 GPU each where present).")
@click.option("--ray-address", default=None, help="Ray cluster to join (default: RAY_ADDRESS, else a local Ray).")
@training_options
def command(build_root, out, models, horizons, seeds, engine, ray_address, **opts) -> None:
    """Train and tabulate the paper's Tables I (TTE 0: model x horizon x ROI) and II (horizon 20:
    model x TTE 10, 20 x ROI) on the datasets of BUILD_ROOT.

    Finished cells are not redone, interrupted ones resume from last.pt, a failing cell is named
    and the others still run (exit status non-zero at the end). Writes RUNS/table1.md,
    table2.md, grid.csv and heatmaps table1.png, table2.png.

    \b
    Example:
      lctrain grid shards/ --out runs/grid --epochs 30
      lctrain grid shards/ --out runs/grid --models disjoint --horizons 20 --seeds 3 --decoded-cache /scratch/lc
      lctrain grid shards/ --out /shared/runs/grid --engine ray --ray-address auto
    """
    from lctrain.data.buildroot import datasets
    from lctrain.data.manifest import load_manifest
    from lctrain.fit.config import FitConfig
    from lctrain.fit.options import FitOptions
    from lctrain.grid import plan_grid, run_grid

    refs = datasets(build_root)
    if not refs:
        from lcprep.errors import MissingInputError

        raise MissingInputError(f"{build_root}: no roi-x*/tte-* datasets in it (a build root of `lcprep build --out`)")
    p = plan_grid(refs, lambda r: load_manifest(r.path).horizon, models, horizons, seeds)
    for note in p.skipped:
        click.echo(f"grid: skipped {note}", err=True)
    if not p.cells:
        from lcprep.errors import ConfigError

        raise ConfigError(f"{build_root}: no cell of Table I (TTE 0) or II (TTE 10, 20) fits its datasets "
                          f"({', '.join(r.name for r in refs)})")
    click.echo(f"grid: {len(p.cells)} run(s) on {len(refs)} dataset(s): Table I {len(p.table1)}, "
               f"Table II {len(p.table2)}",
               err=True)
    base, options = FitConfig(**config_kwargs(opts)), FitOptions(dataset=build_root, out=out, **options_kwargs(opts))
    status = run_grid(p, base, options, out, engine=engine, ray_address=ray_address)  # names the tables it wrote
    click.echo(f"grid: done: {len(status)} run(s) under {out}")
