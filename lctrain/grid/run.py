"""`lctrain grid`: the paper's Tables I and II as one resumable set of ordinary runs.

Cells (every one the build root's datasets allow):

- Table I, classification: TTE 0, every model x observation horizon x ROI scale;
- Table II, prediction: the shortest requested horizon (the paper's 20), every model x TTE 10, 20
  x ROI scale.

Each cell x seed is an ordinary ``lctrain fit`` run folder ``RUNS/<model>/roi-x3/tte-20/h20/seed0``.
A folder whose report.json was written with the same options is finished and not redone; one
holding only last.pt was interrupted and is resumed from it (so a killed grid continues where it
was); a cell that fails is named with its error and the others still run. Cells run one after
another in this process by default, or one Ray task each with ``engine="ray"`` (one GPU per task
when the cluster has GPUs), the engine ``lcprep build --engine ray`` uses.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

from lcprep.errors import ConfigError, LcprepError, needs_extra
from lctrain.fit.config import FitConfig, from_record, record, resume_conflicts
from lctrain.fit.options import FitOptions

from .plan import Cell, GridPlan

_log = logging.getLogger(__name__)


def cell_config(
    base: FitConfig, options: FitOptions, cell: Cell, runs: str | os.PathLike
) -> tuple[FitConfig, FitOptions]:
    return (base.with_(model=cell.model, horizon=cell.horizon, seed=cell.seed),
            options.with_(dataset=cell.dataset, out=str(Path(runs) / cell.run), resume=False))


def is_finished(cfg: FitConfig, opts: FitOptions) -> bool:
    """True when opts.out holds a report.json of a run with these options and at least these epochs;
    a run with other options there is an error (the grid never overwrites a stranger's run)."""
    path = Path(opts.out) / "report.json"
    if not path.is_file():
        return False
    try:
        saved = from_record(json.loads(path.read_text())["config"])
    except (ValueError, KeyError, TypeError, LcprepError) as exc:
        raise ConfigError(f"{path}: not a readable lctrain report ({exc}); remove the run folder to redo it") from None
    conflicts = resume_conflicts(saved, (cfg, opts))
    if conflicts:
        raise ConfigError(f"{opts.out} holds a run with other {', '.join(conflicts)}: "
                          f"use the same options or another --out")
    return saved[0].epochs >= cfg.epochs


def run_cell(cfg: FitConfig, opts: FitOptions) -> str:
    """Train one cell unless it is finished; "done" (nothing to do) or "trained"."""
    if is_finished(cfg, opts):
        return "done"
    from lctrain.fit.train import fit

    resume = (Path(opts.out) / "last.pt").is_file()  # an interrupted run: continue it
    fit(cfg, opts.with_(resume=resume))
    return "trained"


def one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    msg = text[0] if text else ""
    return msg if isinstance(exc, LcprepError) else f"{type(exc).__name__}: {msg}".rstrip(": ")


class GridFailed(LcprepError):
    """Some cells failed; each is named with its error. The others ran and are tabulated."""

    def __init__(self, failures: list[tuple[str, str]], total: int):
        self.failures = failures
        listed = "; ".join(f"{name}: {err}" for name, err in failures)
        super().__init__(f"{len(failures)} of {total} grid cell(s) failed (the others are in the tables): {listed}")


Log = Callable[[str], None]
Cells = Sequence[tuple[Cell, FitConfig, FitOptions]]


def run_local(cfgs: Cells, log: Log = _log.info) -> tuple[dict[str, str], list[tuple[str, str]]]:
    """Cells one after another in this process; returns (status per run, failures)."""
    status: dict[str, str] = {}
    failures: list[tuple[str, str]] = []
    for i, (cell, cfg, opts) in enumerate(cfgs):
        try:
            finished = is_finished(cfg, opts)
            if not finished:
                log(f"grid: [{i + 1}/{len(cfgs)}] {cell.name}: training")
            status[cell.run] = "done" if finished else run_cell(cfg, opts)
        except Exception as exc:  # noqa: BLE001 - one failing cell must not stop the others
            failures.append((cell.name, one_line(exc)))
            log(f"grid: [{i + 1}/{len(cfgs)}] {cell.name}: FAILED: {one_line(exc)}")
    return status, failures


def _ray_cell(fit_record: dict) -> tuple[str, str]:
    """The Ray task: one cell. Its own errors come back as data, so Ray retries only a dead worker."""
    try:
        return "ok", run_cell(*from_record(fit_record))
    except Exception as exc:  # noqa: BLE001
        return "error", one_line(exc)


def run_ray(cfgs: Cells, address: str | None = None, max_retries: int = 2,
            log: Log = _log.info) -> tuple[dict[str, str], list[tuple[str, str]]]:
    """One Ray task per cell (1 GPU each when the cluster has GPUs). A worker that dies (OOM, node
    lost) is retried by Ray and resumes the cell from its last.pt. RUNS must be a folder every
    node sees (a shared filesystem) on a multi-node cluster."""
    try:
        import ray
    except ImportError as exc:
        raise needs_extra("--engine ray", "ray", "ray") from exc
    started = False
    if not ray.is_initialized():
        try:
            ray.init(address=address or os.environ.get("RAY_ADDRESS") or None, include_dashboard=False)
        except ConnectionError as exc:
            raise ConfigError(f"--ray-address {address}: cannot connect to a Ray cluster ({exc})") from exc
        started = True
    try:
        resources = ray.cluster_resources()
        gpus = 1 if resources.get("GPU", 0) >= 1 else 0
        cpus = max(1, int(resources.get("CPU", 1)))
        status: dict[str, str] = {}
        failures: list[tuple[str, str]] = []
        pending = {}
        for cell, cfg, opts in cfgs:
            # A cell's DataLoader workers run inside its task: reserve a CPU for each.
            need = min(cpus, max(1, opts.workers))
            task = ray.remote(num_cpus=need, num_gpus=gpus, max_retries=max_retries, retry_exceptions=False)(_ray_cell)
            pending[task.remote(record(cfg, opts))] = cell
        log(f"grid: {len(pending)} cell(s) submitted to Ray ({cpus} CPU(s), {int(resources.get('GPU', 0))} GPU(s))")
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            cell = pending.pop(done[0])
            try:
                kind, value = ray.get(done[0])
            except ray.exceptions.RayError as exc:
                kind, value = "error", one_line(getattr(exc, "cause", None) or exc)
            if kind == "ok":
                status[cell.run] = value
                log(f"grid: {cell.name}: {value}")
            else:
                failures.append((cell.name, value))
                log(f"grid: {cell.name}: FAILED: {value}")
        return status, failures
    finally:
        if started:
            ray.shutdown()


def run_grid(plan_: GridPlan, base: FitConfig, options: FitOptions, runs: str | os.PathLike, engine: str = "local",
             ray_address: str | None = None, log: Log = _log.info) -> dict[str, str]:
    """Run (or skip, or resume) every cell, then write the tables; raises GridFailed at the end if
    any cell failed (the tables then hold the others). ``base`` and ``options`` hold what the cells
    share; each cell sets its model, horizon, seed, dataset and run folder."""
    from . import tables

    runs = Path(runs)
    runs.mkdir(parents=True, exist_ok=True)
    cfgs = [(c, *cell_config(base, options, c, runs)) for c in plan_.cells]
    if engine == "ray":
        status, failures = run_ray(cfgs, ray_address, log=log)
    elif engine == "local":
        status, failures = run_local(cfgs, log=log)
    else:
        raise ConfigError(f"--engine {engine!r}: choose local or ray")
    written = tables.write_all(plan_, runs, log=log)
    log("grid: wrote " + ", ".join(str(p) for p in written))
    if failures:
        raise GridFailed(sorted(failures), len(cfgs))
    return status


def names(cells: Iterable[Cell]) -> list[str]:
    return [c.name for c in cells]
