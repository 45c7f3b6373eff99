"""The grid's plan: its cells (model x ROI scale x TTE x horizon x seed), which tables they fill,
and what the datasets of a build root allow (the runner, the tables and the heatmaps all read it)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from lcprep.errors import ConfigError
from lctrain.data.buildroot import DatasetRef

TABLE2_TTES = (10, 20)


@dataclass(frozen=True)
class Cell:
    model: str
    roi: int
    tte: int
    horizon: int
    seed: int
    dataset: str  # the dataset folder or URL

    @property
    def run(self) -> str:
        """The run folder relative to RUNS."""
        return f"{self.model}/roi-x{self.roi}/tte-{self.tte}/h{self.horizon}/seed{self.seed}"

    @property
    def name(self) -> str:
        return f"{self.model} roi-x{self.roi} tte-{self.tte} h{self.horizon} seed{self.seed}"


@dataclass
class GridPlan:
    cells: list[Cell]
    table1: list[Cell]  # TTE 0 cells
    table2: list[Cell]  # TTE 10/20 cells at the table-II horizon
    table2_horizon: int
    skipped: list[str] = field(default_factory=list)  # what the datasets do not allow, and why


def plan_grid(refs: Sequence[DatasetRef], stored_horizon: Callable[[DatasetRef], int], models: Sequence[str],
         horizons: Sequence[int], seeds: int) -> GridPlan:
    """Every cell of Tables I and II that the datasets allow, seeds innermost."""
    if not refs:
        raise ConfigError("the build root holds no roi-x*/tte-* datasets")
    h2 = min(horizons)
    t1, t2, skipped = [], [], []
    for ref in refs:
        stored = stored_horizon(ref)
        if ref.tte == 0:
            wanted = list(horizons)
        elif ref.tte in TABLE2_TTES:
            wanted = [h2]
        else:
            skipped.append(f"{ref.name}: TTE {ref.tte} is in neither table (Table I: 0, Table II: 10, 20)")
            continue
        for h in wanted:
            if h > stored:
                skipped.append(f"{ref.name} h{h}: the dataset stores {stored}-frame windows")
                continue
            for model in models:
                cells = [Cell(model, ref.roi, ref.tte, h, s, ref.path) for s in range(seeds)]
                (t1 if ref.tte == 0 else t2).extend(cells)
    order = {m: i for i, m in enumerate(models)}
    key = lambda c: (order[c.model], c.tte, c.horizon, c.roi, c.seed)  # noqa: E731
    t1.sort(key=key)
    t2.sort(key=key)
    return GridPlan(t1 + t2, t1, t2, h2, skipped)
