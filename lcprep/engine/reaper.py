"""The reaper of a local Ray started by a build: when the build dies, however it dies, every
process of that Ray goes too, within a second or so.

Ray ties its GCS and raylet to the driver (``PR_SET_PDEATHSIG``), but the raylet's own children
(``ray::DashboardAgent``, ``ray::RuntimeEnvAgent``, idle workers) are not: after a SIGKILL of the
build they were adopted by init and lived on for a minute and more (the agents notice their
raylet is gone, then wait on the dead GCS to report it). The build therefore starts this small
process beside the Ray it started itself (never for a cluster it joined with an address):

* it is given the build's pid and the pids of the processes Ray started (GCS, raylet, log
  monitor, ...), and keeps the set of those and all their descendants, each with its start time
  (a pid reused by an unrelated process is never touched), refreshed every
  :data:`REFRESH_SECONDS` while the build lives;
* it reads a pipe from the build: the kernel closes it when the build dies, so end of file
  without a ``stop`` line first means "the build is gone": then it SIGKILLs every process of the
  set still alive, again until none is left (at most :data:`KILL_SECONDS`), and exits;
* a clean end of the build (:meth:`lcprep.engine.ray.RayEngine.close`, after ``ray.shutdown()``)
  writes ``stop``: the reaper exits and kills nothing.

It ignores SIGINT, SIGHUP and SIGTERM, so a Ctrl-C or a hang-up that ends the build's process
group still leaves it to clean up. Linux only (it reads ``/proc``); elsewhere none is started.
"""

from __future__ import annotations

import contextlib
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

REFRESH_SECONDS = 0.5
KILL_SECONDS = 5.0
STOP = b"stop\n"


def supported() -> bool:
    return sys.platform.startswith("linux") and Path("/proc/self/stat").exists()


def _stat(pid: int) -> tuple[int, int] | None:
    """(parent pid, start time in clock ticks) of a live, non-zombie process, or None."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2:].split()  # after "pid (comm) "; comm may hold spaces
    if fields[0] in ("Z", "X"):
        return None
    return int(fields[1]), int(fields[19])


def _all() -> dict[int, tuple[int, int]]:
    found = {}
    for entry in os.scandir("/proc"):
        if entry.name.isdigit():
            st = _stat(int(entry.name))
            if st is not None:
                found[int(entry.name)] = st
    return found


def _grow(tracked: dict[int, int], me: int) -> None:
    """Add every live descendant of the tracked processes (with its start time)."""
    procs = _all()
    changed = True
    while changed:
        changed = False
        for pid, (ppid, start) in procs.items():
            if pid not in tracked and pid != me and ppid in tracked and procs.get(ppid, (0, -1))[1] == tracked[ppid]:
                tracked[pid] = start
                changed = True


def _alive(tracked: dict[int, int]) -> dict[int, int]:
    """The tracked processes still running as themselves (same start time)."""
    out = {}
    for pid, start in tracked.items():
        st = _stat(pid)
        if st is not None and st[1] == start:
            out[pid] = start
    return out


def reap(tracked: dict[int, int], me: int) -> None:
    """SIGKILL the tracked processes and whatever they started, until none is left."""
    deadline = time.monotonic() + KILL_SECONDS
    while time.monotonic() < deadline:
        _grow(tracked, me)
        left = _alive(tracked)
        if not left:
            return
        for pid in left:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(pid, signal.SIGKILL)
        time.sleep(0.05)


def main(argv: list[str]) -> int:
    for sig in (signal.SIGINT, signal.SIGHUP, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    driver = int(argv[0])
    me = os.getpid()
    tracked: dict[int, int] = {}
    for pid in map(int, argv[1:]):
        st = _stat(pid)
        if st is not None:
            tracked[pid] = st[1]
    fd = sys.stdin.fileno()
    got = b""
    while True:
        _grow(tracked, me)
        tracked = _alive(tracked)  # the ended ones go (their pids may be reused)
        ready, _, _ = select.select([fd], [], [], REFRESH_SECONDS)
        if ready:
            data = os.read(fd, 64)
            if data:
                got += data
                if STOP in got:
                    return 0
                continue
            break  # end of file: the build is gone (or closed the pipe without a word)
        if os.getppid() != driver:
            break  # adopted by another process: the build died (the pipe should have said so)
    reap(tracked, me)
    return 0


def start(driver_pid: int, roots: list[int]) -> subprocess.Popen | None:
    """Start the reaper of a Ray whose processes ``roots`` were started by ``driver_pid`` (this
    process); None where it cannot run (not Linux) or nothing is to be watched."""
    if not supported() or not roots:
        return None
    return subprocess.Popen(
        [sys.executable, "-m", "lcprep.engine.reaper", str(driver_pid), *map(str, roots)],
        stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, close_fds=True,
    )


def stop(reaper: subprocess.Popen | None) -> None:
    """A clean end: the reaper exits without killing anything."""
    if reaper is None or reaper.stdin is None:
        return
    with contextlib.suppress(OSError, ValueError):
        reaper.stdin.write(STOP)
        reaper.stdin.close()
    with contextlib.suppress(subprocess.TimeoutExpired):
        reaper.wait(timeout=5)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
