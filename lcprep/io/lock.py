"""One build at a time in an OUT: a lock file for a folder, a lease object at a URL.

Two builds into one OUT (a second ``build``, or a ``--resume`` while the first still runs) would
clear each other's ``.work`` and interleave their units. A build therefore holds OUT from before
it writes anything there until it has written ``build.json``; a second one is refused in one line
naming the holder (host, pid, start time).

* A folder: ``OUT/.lcprep.lock``, held with ``flock`` (exclusive, non-blocking). The kernel drops
  the lock when its process dies, however it dies, so a SIGKILLed build never leaves a stale lock:
  ``--resume`` just takes it. The file holds the holder's description, for the message only, and
  is removed when the build ends.
* A URL: an object store has no locks, so ``OUT/.lcprep-lease.json`` is a *lease*: holder, a random
  token and an expiry time, renewed by a thread while the build runs (every ``ttl / 4``) and
  removed at its end. A lease past its expiry, or one whose holder is a dead process on this
  host, is taken over. Writing the lease and reading it back (a different token means another
  build wrote in between) narrows the race of two builds starting at the very same moment; an
  object store without conditional writes cannot close it entirely. Expiry compares the holder's
  clock with ours: clocks more than the ttl apart make a lease look expired too early or too late.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import os
import socket
import threading
import time
import uuid
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from lcprep.errors import LcprepError

LOCK_FILE = ".lcprep.lock"
LEASE_OBJECT = ".lcprep-lease.json"
LOCK_NAMES = frozenset({LOCK_FILE, LEASE_OBJECT})
DEFAULT_LEASE_SECONDS = 120.0


class OutLocked(LcprepError):
    """Another build holds OUT."""


@dataclass(frozen=True)
class Holder:
    host: str
    pid: int
    started: str  # UTC, ISO 8601
    token: str = ""
    expires: float | None = None  # lease only: seconds since the epoch, the holder's clock

    @classmethod
    def me(cls, expires: float | None = None) -> Holder:
        now = dt.datetime.now(dt.timezone.utc).replace(microsecond=0).isoformat()
        return cls(socket.gethostname(), os.getpid(), now, uuid.uuid4().hex, expires)

    def describe(self) -> str:
        text = f"host {self.host}, pid {self.pid}, started {self.started}"
        if self.expires is not None:
            stamp = dt.datetime.fromtimestamp(self.expires, dt.timezone.utc).replace(microsecond=0).isoformat()
            text += f", lease until {stamp}"
        return text

    def to_bytes(self) -> bytes:
        return (json.dumps(asdict(self), sort_keys=True) + "\n").encode()

    @classmethod
    def parse(cls, data: bytes | None) -> Holder | None:
        """The holder a lock file or lease names; None when it names none readable (a lock file
        whose writer was killed before writing, or junk: it vouches for nobody)."""
        if not data:
            return None
        try:
            d = json.loads(data.decode("utf-8"))
            expires = d.get("expires")
            return cls(str(d["host"]), int(d["pid"]), str(d["started"]), str(d.get("token", "")),
                       None if expires is None else float(expires))
        except (ValueError, KeyError, TypeError, AttributeError, UnicodeDecodeError):
            return None

    def dead_here(self) -> bool:
        """Whether this holder is a process of this host that no longer runs."""
        if self.host != socket.gethostname() or self.pid <= 0:
            return False
        try:
            os.kill(self.pid, 0)
        except ProcessLookupError:
            return True
        except PermissionError:
            return False
        return False


def _refusal(out: str, holder: Holder | None) -> OutLocked:
    who = holder.describe() if holder is not None else "a process that has not written its name yet, or tasks of a split build"
    return OutLocked(f"{out} is in use by another lcprep build ({who}); wait for it to finish, or stop it and rerun with --resume")


class FolderLock:
    """``flock`` on ``OUT/.lcprep.lock``; the kernel releases it when the process ends.

    ``shared``: the tasks of a split build (``--num-tasks``) write one OUT together on purpose;
    each holds the lock shared, so they run side by side while a build or a merge (exclusive)
    is refused, and the other way round. A shared holder leaves the file in place (another task
    may hold it); the merge, exclusive, removes it with the rest of ``.work``.
    """

    def __init__(self, out: str | os.PathLike, shared: bool = False):
        self.out = Path(out)
        self.path = self.out / LOCK_FILE
        self.shared = shared
        self._fd: int | None = None
        self._made_out = False

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> None:
        """Take the lock (a no-op when this object holds it); OutLocked names the holder."""
        import fcntl

        if self._fd is not None:
            return
        self._made_out = not self.out.exists()
        self.out.mkdir(parents=True, exist_ok=True)
        for _ in range(10):  # bounded: another build may remove the file between our open and lock
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, (fcntl.LOCK_SH if self.shared else fcntl.LOCK_EX) | fcntl.LOCK_NB)
            except BlockingIOError:
                data = os.pread(fd, 4096, 0)
                os.close(fd)
                self._forget_out()
                raise _refusal(str(self.out), Holder.parse(data)) from None
            except BaseException:
                os.close(fd)
                raise
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if not same:  # we locked a file its last holder had just removed: try the new one
                os.close(fd)
                continue
            if not self.shared:
                os.ftruncate(fd, 0)
                os.pwrite(fd, Holder.me().to_bytes(), 0)
            elif os.fstat(fd).st_size == 0:
                os.pwrite(fd, Holder.me().to_bytes(), 0)  # one task named; a garbled race names none
            self._fd = fd
            return
        raise OutLocked(f"{self.path}: could not take the lock (it keeps being replaced)")

    def release(self) -> None:
        if self._fd is None:
            return
        if not self.shared:
            with contextlib.suppress(FileNotFoundError):
                self.path.unlink()  # while still held, so nobody locks the file we remove
        os.close(self._fd)
        self._fd = None
        self._forget_out()

    def _forget_out(self) -> None:
        # An OUT this lock created and nothing else wrote into goes again (a refused build, or
        # one that failed before writing, leaves nothing behind).
        if self._made_out and not self.shared:
            with contextlib.suppress(OSError):
                self.out.rmdir()


class LeaseLock:
    """A lease object ``OUT/.lcprep-lease.json`` at a URL, renewed while held."""

    def __init__(self, store: Any, ttl: float = DEFAULT_LEASE_SECONDS):
        self.store = store
        self.ttl = float(ttl)
        self.holder: Holder | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _write(self) -> Holder:
        assert self.holder is not None
        self.holder = Holder(self.holder.host, self.holder.pid, self.holder.started, self.holder.token,
                             time.time() + self.ttl)
        self.store.write_bytes(LEASE_OBJECT, self.holder.to_bytes())
        return self.holder

    @property
    def held(self) -> bool:
        return self.holder is not None

    def acquire(self) -> None:
        """Take the lease (a no-op when this object holds it); OutLocked names the holder."""
        if self.holder is not None:
            return
        current = Holder.parse(self.store.read_bytes(LEASE_OBJECT))
        if current is not None and current.expires is not None and current.expires > time.time() and not current.dead_here():
            raise _refusal(self.store.location, current)
        self.holder = Holder.me()
        self._write()
        back = Holder.parse(self.store.read_bytes(LEASE_OBJECT))
        if back is None or back.token != self.holder.token:
            self.holder = None
            raise _refusal(self.store.location, back)
        self._thread = threading.Thread(target=self._renew, name="lcprep-lease", daemon=True)
        self._thread.start()

    def _renew(self) -> None:
        while not self._stop.wait(self.ttl / 4):
            with contextlib.suppress(LcprepError):  # a store that fails now fails the build too
                self._write()

    def release(self) -> None:
        if self.holder is None:
            return
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=30)
        with contextlib.suppress(LcprepError):
            current = Holder.parse(self.store.read_bytes(LEASE_OBJECT))
            if current is not None and current.token == self.holder.token:
                self.store.remove(LEASE_OBJECT)
        self.holder = None


def out_lock(store: Any, lease_seconds: float | None = None) -> FolderLock | LeaseLock:
    """The (not yet acquired) lock of the OUT of ``store``, a LocalStore or a UrlStore."""
    if store.remote:
        return LeaseLock(store, DEFAULT_LEASE_SECONDS if lease_seconds is None else lease_seconds)
    return FolderLock(store.location)


@contextlib.contextmanager
def hold_out(store: Any, lease_seconds: float | None = None) -> Iterator[None]:
    """Hold the OUT of ``store`` for the duration of the block."""
    lock = out_lock(store, lease_seconds)
    lock.acquire()
    try:
        yield
    finally:
        lock.release()
