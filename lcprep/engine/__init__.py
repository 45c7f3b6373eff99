"""Engines: ``map(fn, items)`` over a build's work units, failures as data. ``local`` runs them in
this process or in worker processes, ``ray`` on a Ray cluster (Ray is imported only when used),
``reaper`` ends a local Ray's processes with the build (laid out like datatrove's ``executor/``)."""

from .local import (
    Engine,
    Failure,
    InProcessEngine,
    Outcome,
    ProcessEngine,
    ShippedError,
    UnitsFailed,
    WorkerDied,
    default_workers,
    guarded,
    make_engine,
    rebuild_error,
)
from .ray import RayEngine, make_ray_engine

__all__ = [
    "Engine",
    "Failure",
    "InProcessEngine",
    "Outcome",
    "ProcessEngine",
    "RayEngine",
    "ShippedError",
    "UnitsFailed",
    "WorkerDied",
    "default_workers",
    "guarded",
    "make_engine",
    "make_ray_engine",
    "rebuild_error",
]
