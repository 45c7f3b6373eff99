"""`lctrain grid`: the paper's tables as a set of ordinary runs: the plan of cells, the runner, the
tables and heatmaps written from the runs, and the paper's own figures to compare with."""

from .plan import Cell, GridPlan, plan_grid
from .run import GridFailed, run_grid
from .tables import CellResult, write_all

__all__ = [
    "Cell",
    "CellResult",
    "write_all",
    "GridFailed",
    "GridPlan",
    "plan_grid",
    "run_grid",
]
