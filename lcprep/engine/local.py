"""The engines that map work units, and how a worker's error reaches the parent.

An engine maps a top-level function over picklable items (lcprep.pipeline.units.run_unit over
UnitSpecs): :class:`InProcessEngine` (``--workers 1``), :class:`ProcessEngine` (local processes, the
default), or a distributed engine offering the same ``map`` (lcprep.engine.ray).
"""

from __future__ import annotations

import ctypes
import importlib
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol, TypeVar

from lcprep.errors import LcprepError

T = TypeVar("T")
R = TypeVar("R")

class Engine(Protocol):
    """Maps a top-level function over picklable items; results arrive in any order."""

    workers: int

    def map(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]: ...


class InProcessEngine:
    """``--workers 1``: units run one after another in this process (easiest to debug)."""

    workers = 1

    def map(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]:
        for item in items:
            yield fn(item)


PR_SET_PDEATHSIG = 1  # linux/prctl.h
WATCHDOG_SECONDS = 0.5


def die_with_parent(parent_pid: int) -> None:
    """End this worker process as soon as ``parent_pid`` (the build) is gone, however it died.

    A SIGKILLed build cannot stop its pool, and its workers would go on committing units into an
    OUT that a resumed build is now writing. On Linux the kernel sends the worker SIGKILL when its
    parent ends (``PR_SET_PDEATHSIG``); everywhere a watchdog thread also checks every
    ``WATCHDOG_SECONDS`` that the parent is still this process's parent (an orphan is adopted by
    another). The check right after ``prctl`` covers a parent that died before it was called.
    The resource tracker of multiprocessing ends by itself once the build and its workers are gone
    (it exits when the last holder of its pipe does).
    """
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass  # the watchdog below still ends the worker
    if os.getppid() != parent_pid:
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(WATCHDOG_SECONDS)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, name="lcprep-parent-watchdog", daemon=True).start()


def _init_worker(parent_pid: int | None = None) -> None:
    if parent_pid is not None:
        die_with_parent(parent_pid)
    # Parallelism comes from processes; OpenCV's own threads would only contend with them.
    import cv2

    cv2.setNumThreads(1)


class ShippedError(NamedTuple):
    """An LcprepError on its way from a worker: its class, by name, and its message."""

    module: str
    name: str
    message: str

    def rebuild(self) -> LcprepError:
        return rebuild_error(self.module, self.name, self.message)


@dataclass(frozen=True)
class Outcome:
    """What a worker sends back for one item: its result, or the user error it raised."""

    value: Any = None
    error: ShippedError | None = None


class Failure(NamedTuple):
    """A unit that failed for good, as data: every engine reports its failures as these."""

    unit: str
    error: str


def guarded(call: tuple[Callable[[Any], Any], Any]) -> Outcome:
    """Run fn(item); a user error comes back as data (class and message) instead of raising."""
    fn, item = call
    try:
        return Outcome(fn(item))
    except LcprepError as exc:
        # LcprepError subclasses take custom __init__ arguments, so they do not survive pickling:
        # ship class and message, rebuild in the parent.
        return Outcome(error=ShippedError(type(exc).__module__, type(exc).__qualname__, str(exc)))


def rebuild_error(module: str, name: str, message: str) -> LcprepError:
    """The LcprepError that `guarded` shipped, rebuilt on this side."""
    cls = getattr(importlib.import_module(module), name, LcprepError)
    exc = cls.__new__(cls)
    Exception.__init__(exc, message)
    return exc


class UnitsFailed(LcprepError):
    """Some work units failed for good; each is named with its error (``failures``). The others
    completed and are committed, so ``--resume`` continues from them. Every engine ends its map
    with this (or a subclass) once the other units are done."""

    def __init__(self, failures: Sequence[tuple[str, str]], completed: int = 0, message: str | None = None):
        self.failures = [Failure(*f) for f in failures]
        self.completed = completed
        listed = "; ".join(f"{f.unit}: {f.error}" for f in self.failures)
        super().__init__(
            message
            or f"{len(self.failures)} work unit(s) failed ({completed} completed and kept for --resume): {listed}"
        )


class WorkerDied(UnitsFailed):
    """Worker processes ended without a result (killed, out of memory) for these units, even when
    each was retried alone: the map reports them by name once the other units are done, instead
    of waiting forever."""

    def __init__(self, failures: Sequence[tuple[str, str]], completed: int = 0):
        names = ", ".join(name for name, _ in failures)
        super().__init__(
            failures,
            completed,
            f"a worker process died while running {names} (killed or out of memory), also when retried "
            "alone; finished units are kept: rerun with --resume",
        )


DEFAULT_LOCAL_RETRIES = 2


class ProcessEngine:
    """``--workers N``: N spawned local processes (spawn, not fork: OpenCV and threads are safe).

    concurrent.futures rather than multiprocessing.Pool: a Pool waits forever for the task of a
    worker that was killed; the executor reports it. At most 2N units are queued.

    A dead worker takes the whole pool with it, and with it every unit in flight, so which unit
    killed it is unknown: a new pool is started and each of those units is retried *alone*; one
    whose worker still dies after ``max_retries`` lone attempts is the culprit, and is reported
    (:class:`WorkerDied`, after the other units finished). Innocent units are never charged.
    """

    def __init__(self, workers: int, max_retries: int = DEFAULT_LOCAL_RETRIES):
        self.workers = max(1, int(workers))
        self.max_retries = max(0, int(max_retries))

    def map(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]:
        ctx = multiprocessing.get_context("spawn")

        def pool() -> ProcessPoolExecutor:
            return ProcessPoolExecutor(self.workers, mp_context=ctx, initializer=_init_worker, initargs=(os.getpid(),))

        ex = pool()
        todo = iter(items)
        pending: dict[Future, Any] = {}
        suspects: list[Any] = []  # units in flight when a worker died: rerun one at a time
        lone_deaths: dict[int, int] = {}  # id(unit) -> deaths while it ran alone
        died: list[Failure] = []
        completed = 0

        def fill() -> None:
            if suspects:
                if not pending:
                    item = suspects.pop(0)
                    pending[ex.submit(guarded, (fn, item))] = item
                return
            while len(pending) < 2 * self.workers:
                item = next(todo, _END)
                if item is _END:
                    return
                pending[ex.submit(guarded, (fn, item))] = item

        try:
            fill()
            while pending:
                alone = len(pending) == 1
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                broken = False
                for fut in done:
                    item = pending.pop(fut)
                    try:
                        out = fut.result()
                    except BrokenProcessPool:
                        broken = True
                        if not alone:
                            suspects.append(item)
                            continue
                        n = lone_deaths[id(item)] = lone_deaths.get(id(item), 0) + 1
                        if n <= self.max_retries:
                            suspects.append(item)
                        else:
                            died.append(Failure(_name(item), "its worker process died (killed or out of memory)"))
                        continue
                    if out.error is not None:
                        raise out.error.rebuild()
                    completed += 1
                    yield out.value
                if broken:
                    suspects.extend(pending.values())  # the pool is gone: all in flight are suspects
                    pending.clear()
                    ex.shutdown(wait=True, cancel_futures=True)
                    ex = pool()
                fill()
        finally:
            # Units already running finish and commit (useful to --resume); queued ones are dropped.
            ex.shutdown(wait=True, cancel_futures=True)
        if died:
            raise WorkerDied(sorted(died), completed)


def _name(item: Any) -> str:
    return str(getattr(item, "unit_id", None) or repr(item)[:60])


_END = object()


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def make_engine(workers: int | None) -> Engine:
    n = default_workers() if workers is None or workers <= 0 else int(workers)
    return InProcessEngine() if n == 1 else ProcessEngine(n)
