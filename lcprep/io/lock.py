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
  host, is taken over. The lease is *created* conditionally where the store can (S3's
  ``If-None-Match: *`` through fsspec's ``mode="create"``, fsspec's memory filesystem): of two
  builds creating it at once, one gets "already there". A store may ignore the condition (an
  S3-compatible server without it) or have none; so the lease is then read back after a settle
  delay (``LCPREP_LEASE_SETTLE``, default 2 s): another token there means another build wrote in
  between, and this one is refused. What stays open there: a build whose read of the lease and
  write of its own lease together take longer than the settle delay can still overwrite a lease
  just taken; both then believe they hold it until the next renewal, which reads the lease
  first, finds the other token and stops that build before it publishes anything (:meth:`check`).
  Expiry compares the holder's clock with ours: clocks more than the ttl apart make a lease look
  expired too early or too late.

The same locks serialise ``push`` (the destination: lease at a URL, lock file in a folder) and
``pull`` (the local folder written), against each other and against a build there.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import logging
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
LEASE_SETTLE_ENV = "LCPREP_LEASE_SETTLE"  # seconds between writing a lease and reading it back
DEFAULT_LEASE_SETTLE = 2.0

log = logging.getLogger(__name__)


class OutLocked(LcprepError):
    """Another build holds OUT."""


class LeaseLost(OutLocked):
    """This build's lease on OUT could not be renewed in time, or another build took it over:
    it must not publish anything there."""


def lease_settle() -> float:
    """The settle delay of a lease (:data:`LEASE_SETTLE_ENV`), in seconds."""
    from lcprep.errors import ConfigError

    try:
        value = float(os.environ.get(LEASE_SETTLE_ENV, DEFAULT_LEASE_SETTLE))
    except ValueError:
        raise ConfigError(f"{LEASE_SETTLE_ENV} must be seconds, got {os.environ.get(LEASE_SETTLE_ENV)!r}") from None
    if value < 0:
        raise ConfigError(f"{LEASE_SETTLE_ENV} must be >= 0, got {value}")
    return value


@dataclass(frozen=True)
class Holder:
    host: str
    pid: int
    started: str  # UTC, ISO 8601
    token: str = ""
    expires: float | None = None  # lease only: seconds since the epoch, the holder's clock
    command: str = "build"  # build, push, pull: what holds it, for the message

    @classmethod
    def me(cls, expires: float | None = None, command: str = "build") -> Holder:
        now = dt.datetime.now(dt.timezone.utc).replace(microsecond=0).isoformat()
        return cls(socket.gethostname(), os.getpid(), now, uuid.uuid4().hex, expires, command)

    def describe(self) -> str:
        text = f"host {self.host}, pid {self.pid}, started {self.started}"
        if self.expires is not None:
            stamp = dt.datetime.fromtimestamp(self.expires, dt.timezone.utc).replace(microsecond=0).isoformat()
            text += f", lease until {stamp}"
        return text

    def to_bytes(self) -> bytes:
        return (json.dumps(asdict(self), sort_keys=True) + "\n").encode()

    def renewed(self, expires: float) -> Holder:
        return Holder(self.host, self.pid, self.started, self.token, expires, self.command)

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
                       None if expires is None else float(expires), str(d.get("command", "build")))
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


def _refusal(out: str, holder: Holder | None, command: str = "build") -> OutLocked:
    who = (holder.describe() if holder is not None
           else "a process that has not written its name yet, or tasks of a split build")
    other = holder.command if holder is not None else "build"
    then = "rerun with --resume" if command == "build" else f"rerun the {command}"
    return OutLocked(f"{out} is in use by another lcprep {other} ({who}); wait for it to finish, or stop it and {then}")


class FolderLock:
    """``flock`` on ``OUT/.lcprep.lock``; the kernel releases it when the process ends.

    ``shared``: the tasks of a split build (``--num-tasks``) write one OUT together on purpose;
    each holds the lock shared, so they run side by side while a build or a merge (exclusive)
    is refused, and the other way round. A shared holder leaves the file in place (another task
    may hold it); the merge, exclusive, removes it with the rest of ``.work``.
    """

    def __init__(self, out: str | os.PathLike, shared: bool = False, command: str = "build"):
        self.out = Path(out)
        self.path = self.out / LOCK_FILE
        self.shared = shared
        self.command = command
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
                raise _refusal(str(self.out), Holder.parse(data), self.command) from None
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
            me = Holder.me(command=self.command).to_bytes()
            if not self.shared:
                os.ftruncate(fd, 0)
                os.pwrite(fd, me, 0)
            elif os.fstat(fd).st_size == 0:
                os.pwrite(fd, me, 0)  # one task named; a garbled race names none
            self._fd = fd
            return
        raise OutLocked(f"{self.path}: could not take the lock (it keeps being replaced)")

    def check(self) -> None:
        """Before publishing: the lock is still ours. The kernel holds an flock as long as the
        process lives; only a lock file removed or replaced under us (someone deleted OUT's
        contents) loses it."""
        if self._fd is None:
            raise LeaseLost(f"{self.path}: not held by this {self.command}; refusing to publish")
        try:
            same = os.fstat(self._fd).st_ino == os.stat(self.path).st_ino
        except FileNotFoundError:
            same = False
        if not same:
            raise LeaseLost(f"{self.path}: the lock file was removed or replaced while this {self.command} ran; "
                            "refusing to publish (another process may be writing here)")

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
    """A lease object ``OUT/.lcprep-lease.json`` at a URL, renewed while held.

    ``settle``: seconds between writing the lease and reading it back (None: from
    :data:`LEASE_SETTLE_ENV`). A renewal that fails (the store is down) is a warning; once the
    lease's expiry passes without a renewal, or the renewal finds another build's lease, it is
    lost: :meth:`check`, which the build and ``push`` call before each manifest and before
    ``build.json``, then raises :class:`LeaseLost`, so nothing is published under a lease that
    another build may hold by now.
    """

    def __init__(self, store: Any, ttl: float = DEFAULT_LEASE_SECONDS, settle: float | None = None,
                 command: str = "build"):
        self.store = store
        self.ttl = float(ttl)
        self.settle = lease_settle() if settle is None else float(settle)
        self.command = command
        self.holder: Holder | None = None
        self.lost: str | None = None  # why the lease is no longer ours
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def where(self) -> str:
        return f"{self.store.location.rstrip('/')}/{LEASE_OBJECT}"

    @property
    def held(self) -> bool:
        return self.holder is not None

    def _read(self) -> Holder | None:
        return Holder.parse(self.store.read_bytes(LEASE_OBJECT))

    def acquire(self) -> None:
        """Take the lease (a no-op when this object holds it); OutLocked names the holder."""
        if self.holder is not None:
            return
        self.store.makedirs()  # a folder used as a lease store (a no-op at a URL)
        current = self._read()
        if current is not None:
            if current.expires is not None and current.expires > time.time() and not current.dead_here():
                raise _refusal(self.store.location, current, self.command)
            self.store.remove(LEASE_OBJECT)  # stale: taken over (a race of two takers: see below)
        me = Holder.me(time.time() + self.ttl, self.command)
        created = self.store.create(LEASE_OBJECT, me.to_bytes())
        if created is False:  # another build created it first, or our own retried request did
            back = self._read()
            if back is None or back.token != me.token:
                raise _refusal(self.store.location, back, self.command)
        if self.settle > 0:
            time.sleep(self.settle)  # a build that read "no lease" before our write lands now
        back = self._read()
        if back is None or back.token != me.token:
            raise _refusal(self.store.location, back, self.command)
        self.holder = back
        self.lost = None
        self._stop.clear()
        self._thread = threading.Thread(target=self._renew, name="lcprep-lease", daemon=True)
        self._thread.start()

    def _renew(self) -> None:
        failing = False
        while not self._stop.wait(self.ttl / 4):
            holder = self.holder
            if holder is None or self.lost is not None:
                return
            if holder.expires is not None and time.time() >= holder.expires:
                self._lose(f"it expired at {_stamp(holder.expires)} before it could be renewed")
                return
            try:
                current = self._read()
                if current is None or current.token != holder.token:
                    taker = current.describe() if current is not None else "nobody: it was removed"
                    self._lose(f"it was taken over ({taker})")
                    return
                renewed = holder.renewed(time.time() + self.ttl)
                self.store.write_bytes(LEASE_OBJECT, renewed.to_bytes())
            except LcprepError as exc:
                log.warning("%s: cannot renew this %s's lease (%s); it expires at %s, and the %s stops before "
                            "publishing anything unless a renewal succeeds by then",
                            self.where, self.command, exc, _stamp(holder.expires or 0), self.command)
                failing = True
                continue
            self.holder = renewed
            if failing:
                log.warning("%s: lease renewed again", self.where)
                failing = False

    def _lose(self, why: str) -> None:
        # Announce first, then publish the state: whoever waits on ``lost`` (a test, a build's
        # check) then finds the warning already logged.
        log.warning("%s: this %s lost its lease: %s; it stops before publishing anything", self.where,
                    self.command, why)
        self.lost = why

    def check(self) -> None:
        """Before publishing: the lease is still ours (read again now, and not expired), or
        :class:`LeaseLost` says why not. A store that cannot be read now is its own error."""
        if self.holder is None:
            raise LeaseLost(f"{self.where}: not held by this {self.command}; refusing to publish")
        if self.lost is None:
            expires = self.holder.expires
            if expires is not None and time.time() >= expires:
                self._lose(f"it expired at {_stamp(expires)} before it could be renewed")
            else:
                current = self._read()
                if current is None or current.token != self.holder.token:
                    taker = current.describe() if current is not None else "nobody: it was removed"
                    self._lose(f"it was taken over ({taker})")
        if self.lost is not None:
            then = "rerun with --resume" if self.command == "build" else f"rerun the {self.command}"
            raise LeaseLost(f"{self.where}: this {self.command} lost its lease ({self.lost}); nothing more "
                            f"is published under it: {then} once no other lcprep {self.command} writes there")

    def release(self) -> None:
        if self.holder is None:
            return
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=30)
        with contextlib.suppress(LcprepError):
            current = self._read()
            if current is not None and current.token == self.holder.token:
                self.store.remove(LEASE_OBJECT)
        self.holder = None


def _stamp(seconds: float) -> str:
    return dt.datetime.fromtimestamp(seconds, dt.timezone.utc).replace(microsecond=0).isoformat()


def out_lock(store: Any, lease_seconds: float | None = None, command: str = "build") -> FolderLock | LeaseLock:
    """The (not yet acquired) lock of the OUT of ``store``, a LocalStore or a UrlStore."""
    if store.remote:
        return LeaseLock(store, DEFAULT_LEASE_SECONDS if lease_seconds is None else lease_seconds, command=command)
    return FolderLock(store.location, command=command)


@contextlib.contextmanager
def hold_out(store: Any, lease_seconds: float | None = None,
             command: str = "build") -> Iterator[FolderLock | LeaseLock]:
    """Hold the OUT of ``store`` for the duration of the block; yields the lock (its ``check``
    before publishing)."""
    lock = out_lock(store, lease_seconds, command)
    lock.acquire()
    try:
        yield lock
    finally:
        lock.release()
