"""The Ray engine: the build's work units as Ray tasks, on an existing cluster or a local one.

Same interface as the local engines in :mod:`lcprep.engine.local` (``map(fn, items)``, results in any
order), so planner, extractor and packer are the very same code; only where a unit runs changes.
A task whose worker process dies (killed, out of memory, node lost) is retried by Ray
(``max_retries``). A unit that fails with an error of its own is not retried: the other units
still run to completion (their commit markers stay valid for a resume), then every failed unit is
reported by name with its error.

Ray is an optional extra ([ray]); nothing else in lcprep imports it.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator
from typing import Any, TypeVar

from lcprep.engine.local import Failure, Outcome, UnitsFailed, guarded
from lcprep.errors import ConfigError, needs_extra

T = TypeVar("T")
R = TypeVar("R")

DEFAULT_MAX_RETRIES = 3


def _import_ray():
    try:
        import ray
    except ImportError as exc:
        raise needs_extra("--engine ray", "ray", "ray") from exc
    return ray


def unit_name(item: Any) -> str:
    """How a failed item is named: its unit id (``r1d1-000000``) and drive when it has them."""
    unit = getattr(item, "unit_id", None)
    if unit is not None:
        return str(unit)
    return repr(item) if len(repr(item)) <= 80 else repr(item)[:77] + "..."


def _run(call: tuple[Callable[[Any], Any], Any]) -> Outcome:
    """The Ray task: one item. A user error comes back as data, so Ray does not retry it."""
    import cv2

    cv2.setNumThreads(1)  # parallelism comes from tasks; OpenCV's threads would contend with them
    return guarded(call)


class RayEngine:
    """Run ``fn`` over items as Ray tasks. ``address`` None starts a local Ray with ``workers`` CPUs
    (all of this machine's when None); otherwise it joins that cluster (``auto``, ``ray://h:10001``).

    At most ``2 * workers`` tasks are in flight, so a long list of units is submitted as the
    cluster frees up, never all at once.
    """

    def __init__(
        self,
        address: str | None = None,
        workers: int | None = None,
        max_retries: int = DEFAULT_MAX_RETRIES,
    ):
        self._ray = ray = _import_ray()
        self.max_retries = int(max_retries)
        self._started = False
        self._reaper = None
        if not ray.is_initialized():
            # No dashboard (nothing here serves it). Without an address, always a new local Ray
            # ("local"): ray.init() alone would join a cluster a `ray start` left on this machine.
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": True}
            if address:
                kwargs["address"] = address
            else:
                kwargs["address"] = "local"
                if workers:
                    kwargs["num_cpus"] = int(workers)
            try:
                ray.init(**kwargs)
            except ConnectionError as exc:
                raise ConfigError(f"--ray-address {address}: cannot connect to a Ray cluster ({exc})") from exc
            self._started = True
            if not address:
                self._reaper = _start_reaper(ray)
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.workers = max(1, min(int(workers), cpus) if workers else cpus)

    def map(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]:
        ray = self._ray
        task = ray.remote(num_cpus=1, max_retries=self.max_retries, retry_exceptions=False)(_run)
        window = 2 * self.workers
        pending: dict[Any, T] = {}
        failures: list[Failure] = []
        completed = 0
        source = iter(items)
        exhausted = False
        while pending or not exhausted:
            while not exhausted and len(pending) < window:
                try:
                    item = next(source)
                except StopIteration:
                    exhausted = True
                    break
                pending[task.remote((fn, item))] = item
            if not pending:
                break
            done, _ = ray.wait(list(pending), num_returns=1)
            ref = done[0]
            item = pending.pop(ref)
            try:
                out = ray.get(ref)
            except ray.exceptions.RayError as exc:
                # The worker died max_retries + 1 times, or the task raised an unexpected error.
                failures.append(Failure(unit_name(item), _describe(exc)))
                continue
            if out.error is not None:
                failures.append(Failure(unit_name(item), str(out.error.rebuild())))
                continue
            completed += 1
            yield out.value
        if failures:
            raise UnitsFailed(sorted(failures), completed)

    def close(self) -> None:
        """Shut down the local Ray this engine started (a joined cluster is left running)."""
        if self._started and self._ray.is_initialized():
            self._ray.shutdown()
            self._started = False
        from lcprep.engine import reaper as ray_reaper

        ray_reaper.stop(self._reaper)  # after the shutdown: a clean end, nothing to kill
        self._reaper = None


def _start_reaper(ray: Any):
    """A reaper (lcprep.engine.reaper) for the processes of the local Ray this process just started,
    so that they end with the build even when it is SIGKILLed. Only processes this Ray node
    started are watched (its GCS, raylet, log monitor, ... and their descendants)."""
    from lcprep.engine import reaper as ray_reaper

    try:
        node = ray._private.worker._global_node  # Ray's own record of what ray.init started
    except AttributeError:  # another Ray: no reaper (Ray's fate-sharing still ends GCS and raylet)
        node = None
    roots = []
    for infos in (getattr(node, "all_processes", None) or {}).values():
        for info in infos:
            pid = getattr(getattr(info, "process", None), "pid", None)
            if isinstance(pid, int):
                roots.append(pid)
    return ray_reaper.start(os.getpid(), sorted(roots))


def _describe(exc: Exception) -> str:
    cause = getattr(exc, "cause", None)
    if cause is not None and not isinstance(cause, type(exc)):
        return f"{type(cause).__name__}: {cause}"
    first = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {first[0] if first else ''}".rstrip(": ")


def make_ray_engine(address: str | None = None, workers: int | None = None) -> RayEngine:
    """The engine behind ``lcprep build --engine ray [--ray-address A] [--workers N]``."""
    return RayEngine(address=address or os.environ.get("RAY_ADDRESS") or None, workers=workers)
