"""Option types shared by lctrain commands: comma-separated lists, range-checked (--roi is
lcprep.clikit.RoiOption, the one ROI syntax of both command lines)."""

from __future__ import annotations

from collections.abc import Sequence

import click


class IntList(click.ParamType):
    """Comma-separated integers, each within [lo, hi], no repeats: ``20,30,40``."""

    name = "N,N,..."

    def __init__(self, lo: int, hi: int):
        self.lo, self.hi = lo, hi

    def convert(self, value, param, ctx) -> tuple[int, ...]:
        if isinstance(value, tuple):
            return value
        try:
            items = tuple(int(x) for x in str(value).split(","))
        except ValueError:
            self.fail(f"{value!r}: expected comma-separated integers like 20,30,40", param, ctx)
        bad = [x for x in items if not self.lo <= x <= self.hi]
        if bad:
            self.fail(f"{value!r}: each value must be in {self.lo}..{self.hi}", param, ctx)
        if len(set(items)) != len(items):
            self.fail(f"{value!r}: a value is repeated", param, ctx)
        return items


class ChoiceList(click.ParamType):
    """Comma-separated names from a fixed set, no repeats: ``disjoint,multiplier``."""

    name = "NAME,NAME,..."

    def __init__(self, choices: Sequence[str]):
        self.choices = tuple(choices)

    def convert(self, value, param, ctx) -> tuple[str, ...]:
        if isinstance(value, tuple):
            return value
        items = tuple(x.strip() for x in str(value).split(",") if x.strip())
        bad = [x for x in items if x not in self.choices]
        if not items or bad:
            self.fail(f"{value!r}: choose from {', '.join(self.choices)} (comma-separated)", param, ctx)
        if len(set(items)) != len(items):
            self.fail(f"{value!r}: a name is repeated", param, ctx)
        return items
