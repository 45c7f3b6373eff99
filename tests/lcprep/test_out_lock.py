"""One build at a time per OUT (lcprep.lock): a lock file for folders, a lease object at a URL."""

# ruff: noqa: F811  (the loopback server fixtures are imported, then requested by name)

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from servers import s3_bucket, s3_server  # noqa: F401

from lcprep.build import build
from lcprep.config import BuildConfig
from lcprep.io.lock import (
    LEASE_OBJECT,
    LOCK_FILE,
    FolderLock,
    Holder,
    LeaseLock,
    LeaseLost,
    OutLocked,
)
from lcprep.io.store import open_store

CFG = BuildConfig(scales=(3,), ttes=(10,), horizon=10, nlc_stride=10, size=32)
ARGS = ["--roi", "x3", "--tte", "10", "--horizon", "10", "--nlc-stride", "10", "--size", "32"]


def tree(out: Path) -> dict[str, bytes]:
    return {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}


def cli(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "lcprep", *argv], capture_output=True, text=True, timeout=120)


# A build that pauses once OUT is claimed, until the test lets it go: the second build then
# certainly meets a running one, however fast the machine.
_PAUSED_BUILD = """
import sys, time
from pathlib import Path
import lcprep.build.local as b
gate = Path(sys.argv[1])
claim = b.claim  # how lcprep.build.local claims OUT (lcprep.build.state.claim)
def paused(*args, **kwargs):
    result = claim(*args, **kwargs)
    (gate / "ready").touch()
    deadline = time.monotonic() + 60
    while not (gate / "go").exists() and time.monotonic() < deadline:
        time.sleep(0.01)
    return result
b.claim = paused
from lcprep.cli import main
main(sys.argv[2:])
"""


def test_a_second_build_and_a_resume_are_refused_while_one_runs(mini_root, tmp_path):
    ref = tmp_path / "ref"
    build([mini_root], ref, CFG, workers=1)
    out = tmp_path / "out"
    argv = [sys.executable, "-c", _PAUSED_BUILD, str(tmp_path), "build", str(mini_root), "--out", str(out), *ARGS,
            "--workers", "1", "-q"]
    first = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (tmp_path / "ready").exists() and first.poll() is None:
            time.sleep(0.01)
        assert first.poll() is None, first.stderr.read()
        for extra in ([], ["--resume"], ["--overwrite"]):
            r = cli("build", str(mini_root), "--out", str(out), *ARGS, "--workers", "1", "-q", *extra)
            assert r.returncode == 2, (extra, r.stderr)
            assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr
            assert f"pid {first.pid}" in r.stderr and socket.gethostname() in r.stderr, r.stderr
    finally:
        (tmp_path / "go").touch()
        _, err = first.communicate(timeout=120)
    assert first.returncode == 0, err
    assert tree(out) == tree(ref)  # the refused builds changed nothing, and the lock file is gone
    assert not (out / LOCK_FILE).exists()


def test_a_killed_builds_lock_is_released_by_the_kernel(tmp_path):
    out = tmp_path / "out"
    code = (
        "import sys, os, time\n"
        "from lcprep.io.lock import FolderLock\n"
        "FolderLock(sys.argv[1]).acquire()\n"
        "print('held', flush=True)\n"
        "time.sleep(60)\n"
    )
    holder = subprocess.Popen([sys.executable, "-c", code, str(out)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(OutLocked, match=f"pid {holder.pid}"):
            FolderLock(out).acquire()
    finally:
        holder.kill()
        holder.wait()
    assert (out / LOCK_FILE).exists()  # left behind by the killed holder, but no longer locked
    lock = FolderLock(out)
    lock.acquire()
    assert Holder.parse((out / LOCK_FILE).read_bytes()).pid == os.getpid()
    lock.release()
    assert not (out / LOCK_FILE).exists()


def test_a_refused_build_into_a_new_folder_leaves_no_folder(tmp_path):
    out = tmp_path / "out"
    lock = FolderLock(out)
    lock.acquire()
    lock.acquire()  # taking it again is a no-op
    other = FolderLock(out)
    with pytest.raises(OutLocked):
        other.acquire()
    lock.release()
    assert not out.exists()


def test_lease_at_a_url_refuses_a_live_holder_and_takes_over_a_stale_one(s3_bucket):
    store = open_store(f"{s3_bucket}/out")
    first = LeaseLock(store, ttl=60)
    first.acquire()
    try:
        lease = json.loads(store.read_bytes(LEASE_OBJECT))
        assert lease["pid"] == os.getpid() and lease["host"] == socket.gethostname() and lease["expires"] > time.time()
        with pytest.raises(OutLocked, match=f"host {socket.gethostname()}, pid {os.getpid()}, started .* lease until"):
            LeaseLock(store, ttl=60).acquire()
    finally:
        first.release()
    assert store.read_bytes(LEASE_OBJECT) is None

    # Expired: taken over whoever held it.
    gone = Holder("elsewhere", 1, "2026-01-01T00:00:00+00:00", "t", time.time() - 1)
    store.write_bytes(LEASE_OBJECT, gone.to_bytes())
    lock = LeaseLock(store, ttl=60)
    lock.acquire()
    lock.release()
    # Not expired, but its holder is a dead process of this host (a SIGKILLed build).
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    store.write_bytes(LEASE_OBJECT, Holder(socket.gethostname(), dead.pid, "x", "t", time.time() + 600).to_bytes())
    lock = LeaseLock(store, ttl=60)
    lock.acquire()
    lock.release()
    # Not expired, held on another host: refused.
    store.write_bytes(LEASE_OBJECT, Holder("elsewhere", 1, "x", "t", time.time() + 600).to_bytes())
    with pytest.raises(OutLocked, match="host elsewhere, pid 1"):
        LeaseLock(store, ttl=60).acquire()


def test_lease_is_renewed_while_held(s3_bucket):
    store = open_store(f"{s3_bucket}/out")
    # ttl 10 s (renewals every 2.5 s): the expiry runs from the lease's write, before acquire's
    # read-back; at load 25 the loopback S3 took over 2 s for those requests and a 2 s lease expired
    # before its first renewal (a lease past its expiry is lost, never renewed). The wait polls for
    # the renewal itself.
    lock = LeaseLock(store, ttl=10.0)
    lock.acquire()
    try:
        first = json.loads(store.read_bytes(LEASE_OBJECT))["expires"]
        assert wait_for(lambda: json.loads(store.read_bytes(LEASE_OBJECT))["expires"] > first, 60), lock.lost
        assert lock.lost is None
    finally:
        lock.release()


def test_build_to_a_url_held_by_another_build_is_refused(mini_root, s3_bucket):
    url = f"{s3_bucket}/out"
    store = open_store(url)
    store.write_bytes(LEASE_OBJECT,
                      Holder("elsewhere", 42, "2026-12-15T12:00:00+00:00", "t", time.time() + 600).to_bytes())
    with pytest.raises(OutLocked, match="host elsewhere, pid 42"):
        build([mini_root], url, CFG, workers=1)
    assert store.names() == [LEASE_OBJECT]  # nothing else written


# A split-build task paused once it holds OUT (shared), until the test lets it go.
_PAUSED_TASK = """
import sys, time
from pathlib import Path
import lcprep.build.tasks as m
gate = Path(sys.argv[1])
claim = m.claim  # how lcprep.build.tasks's tasks claim OUT (lcprep.build.state.claim)
def paused(*args, **kwargs):
    result = claim(*args, **kwargs)
    (gate / "ready").touch()
    deadline = time.monotonic() + 60
    while not (gate / "go").exists() and time.monotonic() < deadline:
        time.sleep(0.01)
    return result
m.claim = paused
from lcprep.cli import main
main(sys.argv[2:])
"""


def test_split_build_tasks_share_out_but_a_build_or_a_merge_is_refused_meanwhile(mini_root, tmp_path):
    ref = tmp_path / "ref"
    build([mini_root], ref, CFG, workers=1)
    out = tmp_path / "out"
    task = ["build", str(mini_root), "--out", str(out), *ARGS, "--workers", "1", "-q", "--num-tasks", "2"]
    first = subprocess.Popen([sys.executable, "-c", _PAUSED_TASK, str(tmp_path), *task, "--task-index", "0"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (tmp_path / "ready").exists() and first.poll() is None:
            time.sleep(0.01)
        assert first.poll() is None, first.stderr.read()
        r = cli(*task, "--task-index", "1")  # the other task runs beside it
        assert r.returncode == 0, r.stderr
        for argv in (["build", str(mini_root), "--out", str(out), *ARGS, "--workers", "1", "-q", "--overwrite"],
                     ["merge", str(out)]):
            r = cli(*argv)
            assert (r.returncode == 2 and r.stderr.count("\n") == 1
                    and "in use by another lcprep build" in r.stderr), r.stderr
    finally:
        (tmp_path / "go").touch()
        _, err = first.communicate(timeout=120)
    assert first.returncode == 0, err
    r = cli("merge", str(out))
    assert r.returncode == 0, r.stderr
    assert tree(out) == tree(ref)  # the lock file went with the merge


# ----------------------------------------------------------------------------- push and pull


def test_a_second_push_to_one_url_is_refused_naming_the_holder(s3_bucket, tmp_path):
    from servers import write_tiny_dataset

    src = tmp_path / "src"
    write_tiny_dataset(src)
    url = f"{s3_bucket}/pushed"
    held = LeaseLock(open_store(url), ttl=60, command="push")
    held.acquire()  # a push of this process, running
    try:
        for what in (src, src / "roi-x3" / "tte-20"):
            r = cli("push", str(what), url, "-q")
            assert r.returncode == 2 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr
            assert f"{url} is in use by another lcprep push (host {socket.gethostname()}, pid {os.getpid()}" in r.stderr
            assert "rerun the push" in r.stderr, r.stderr
        assert open_store(url).names() == [LEASE_OBJECT]  # nothing uploaded
    finally:
        held.release()
    r = cli("push", str(src), url, "-q")
    assert r.returncode == 0, r.stderr
    assert LEASE_OBJECT not in open_store(url).names()  # the push removed its lease


def test_a_pull_into_a_folder_another_pull_or_a_build_writes_is_refused(s3_bucket, tmp_path):
    from servers import tree_bytes, write_tiny_dataset

    src = tmp_path / "src"
    write_tiny_dataset(src)
    url = f"{s3_bucket}/pulled"
    assert cli("push", str(src), url, "-q").returncode == 0
    dest = tmp_path / "dest"
    for command in ("pull", "build"):
        held = FolderLock(dest, command=command)
        held.acquire()
        try:
            r = cli("pull", url, str(dest), "-q")
            assert r.returncode == 2 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr
            assert (f"{dest} is in use by another lcprep {command} "
                    f"(host {socket.gethostname()}, pid {os.getpid()}") in r.stderr
            assert not list(dest.rglob("*.tar"))
        finally:
            held.release()
    r = cli("pull", url, str(dest), "-q")
    assert r.returncode == 0, r.stderr
    assert tree_bytes(dest) == tree_bytes(src) and not (dest / LOCK_FILE).exists()
    # A build cannot start in a folder a pull writes.
    held = FolderLock(dest, command="pull")
    held.acquire()
    try:
        r = cli("build", str(tmp_path / "nowhere"), "--out", str(dest), *ARGS, "-q")
        assert r.returncode != 0 and r.stderr.count("\n") == 1, r.stderr
    finally:
        held.release()


# ----------------------------------------------------------------------------- lease races


class _ReadsNothingFirst:
    """A store whose first read of the lease says "none": this build read it just before the
    other build's lease landed (the race of two builds starting at one moment)."""

    def __init__(self, store, conditional: bool = True):
        self.store, self.conditional, self.first = store, conditional, True
        self.remote = True

    def __getattr__(self, name):
        return getattr(self.store, name)

    def read_bytes(self, name):
        if self.first:
            self.first = False
            return None
        return self.store.read_bytes(name)

    def remove(self, name):
        return self.store.remove(name)

    def create(self, name, data):
        if self.conditional:
            return self.store.create(name, data)
        self.store.write_bytes(name, data)  # a store without conditional writes
        return None


@pytest.fixture(params=["memory", "local", "s3"])
def lease_store(request, tmp_path):
    if request.param == "memory":
        return open_store(f"memory://lcprep-lease-{tmp_path.name}/out")
    if request.param == "local":
        return open_store(tmp_path / "out")
    return open_store(f"{request.getfixturevalue('s3_bucket')}/out")


def test_conditional_creation_refuses_the_second_of_two_simultaneous_leases(lease_store):
    first = LeaseLock(lease_store, ttl=60, settle=0)
    first.acquire()
    try:
        late = LeaseLock(_ReadsNothingFirst(lease_store), ttl=60, settle=0)
        with pytest.raises(OutLocked, match=f"pid {os.getpid()}"):
            late.acquire()  # it saw no lease, but could not create one over the first build's
        assert Holder.parse(lease_store.read_bytes(LEASE_OBJECT)).token == first.holder.token
        first.check()
    finally:
        first.release()
    assert lease_store.read_bytes(LEASE_OBJECT) is None


def test_without_conditional_writes_the_settle_delay_leaves_one_holder(lease_store):
    import threading

    results: dict[str, object] = {}

    def take(name: str, lock: LeaseLock) -> None:
        try:
            lock.acquire()
            results[name] = lock
        except OutLocked as exc:
            results[name] = exc

    first = LeaseLock(_ReadsNothingFirst(lease_store, conditional=False), ttl=60, settle=0.6)
    second = LeaseLock(_ReadsNothingFirst(lease_store, conditional=False), ttl=60, settle=0.6)
    t1 = threading.Thread(target=take, args=("first", first))
    t1.start()
    deadline = time.monotonic() + 10
    while lease_store.read_bytes(LEASE_OBJECT) is None and time.monotonic() < deadline:
        time.sleep(0.01)
    take("second", second)  # wrote over the first one's lease, inside its settle delay
    t1.join(10)
    try:
        holders = [n for n, r in results.items() if isinstance(r, LeaseLock)]
        assert holders == ["second"], results
        assert isinstance(results["first"], OutLocked)
    finally:
        second.release()


class _Breakable:
    """A store that can be made to fail (down) and to return another build's lease (taken over)."""

    def __init__(self, store):
        self.store, self.down, self.remote = store, False, True

    def __getattr__(self, name):
        return getattr(self.store, name)

    def _up(self):
        from lcprep.io.urls import RemoteError

        if self.down:
            raise RemoteError(f"{self.store.location}/{LEASE_OBJECT}: the store did not answer (test)")

    def read_bytes(self, name):
        self._up()
        return self.store.read_bytes(name)

    def write_bytes(self, name, data, durable=True):
        self._up()
        return self.store.write_bytes(name, data)


def test_a_lease_that_cannot_be_renewed_warns_and_is_lost_at_its_expiry(tmp_path, caplog):
    store = _Breakable(open_store(f"memory://lcprep-renew-{tmp_path.name}/out"))
    # ttl 2 s: the renewal thread first wakes at 0.5 s, so a loaded machine still lets it try (and
    # warn) before the lease expires; the wait polls for what the assertions need.
    lock = LeaseLock(store, ttl=2.0, settle=0)
    lock.acquire()
    try:
        store.down = True
        with caplog.at_level("WARNING", logger="lcprep.io.lock"):
            assert wait_for(lambda: lock.lost is not None and "lost its lease" in caplog.text, 20)
        assert "cannot renew this build's lease" in caplog.text and "stops before publishing" in caplog.text
        assert "lost its lease: it expired" in caplog.text
        store.down = False  # back, but too late: another build may have taken OUT meanwhile
        with pytest.raises(LeaseLost, match=r"lost its lease \(it expired at .* before it could be renewed\)"):
            lock.check()
    finally:
        lock.release()


def test_a_lease_taken_over_is_lost_and_check_refuses_to_publish(tmp_path):
    store = open_store(f"memory://lcprep-taken-{tmp_path.name}/out")
    lock = LeaseLock(store, ttl=2.0, settle=0)  # renewals every 0.5 s: rarely mid-renewal at the write below
    lock.acquire()
    try:
        lock.check()  # held: nothing raised
        store.write_bytes(LEASE_OBJECT, Holder("elsewhere", 7, "x", "other", time.time() + 600).to_bytes())
        with pytest.raises(LeaseLost, match="taken over .host elsewhere, pid 7"):
            lock.check()  # at once, without waiting for the renewal
        # The renewal thread ends (it finds the lease lost) without writing over the other lease:
        # wait for it to end, not for a time it may or may not have run in.
        lock._thread.join(30)
        assert not lock._thread.is_alive()
        assert Holder.parse(store.read_bytes(LEASE_OBJECT)).token == "other"
    finally:
        lock.release()
    assert Holder.parse(store.read_bytes(LEASE_OBJECT)).token == "other"  # not removed either


def wait_for(cond, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.02)
    return False


@pytest.mark.parametrize("how", ["taken-over", "store-down"])
def test_a_build_that_lost_its_lease_publishes_nothing(mini_root, s3_bucket, monkeypatch, how):
    import lcprep.io.lock as lock_module
    from lcprep.pipeline.units import run_unit

    url = f"{s3_bucket}/out-{how}"
    store = open_store(url)
    monkeypatch.setattr(lock_module, "DEFAULT_LEASE_SECONDS", 0.6)
    real_read = store.read_bytes.__func__
    broken = {"on": False}

    def read_bytes(self, name):
        if broken["on"] and name == LEASE_OBJECT:
            from lcprep.io.urls import RemoteError

            raise RemoteError(f"{self.location}/{name}: the store did not answer (test)")
        return real_read(self, name)

    monkeypatch.setattr(type(store), "read_bytes", read_bytes)
    seen = []

    done = threading.Event()

    def other_build() -> None:
        # The taker is a live build: it renews its own lease (as ours renews ours), so a renewal of
        # ours that read the lease just before the takeover and wrote just after it cannot hide it
        # (a test that wrote the takeover once lost that race under load, 1 run in ~10 at load 4-5).
        other = Holder("elsewhere", 9, "x", "other", time.time() + 600).to_bytes()
        while not done.is_set():
            store.write_bytes(LEASE_OBJECT, other)
            done.wait(0.05)

    taker = threading.Thread(target=other_build, daemon=True)

    def run(spec):
        if not seen:
            seen.append(1)
            if how == "taken-over":  # another build took OUT over (its lease looked expired to it)
                taker.start()
            else:  # the lease object cannot be read or renewed until well past its expiry
                broken["on"] = True
                time.sleep(1.2)
                broken["on"] = False
        return run_unit(spec)

    try:
        with pytest.raises(LeaseLost, match=f"{url}/{LEASE_OBJECT}: this build lost its lease") as exc:
            build([mini_root], url, CFG, workers=1, run=run)
    finally:
        done.set()
        if taker.is_alive():
            taker.join(timeout=5)
    assert "\n" not in str(exc.value)
    names = {n for n in store.names()}
    assert "build.json" not in names
    assert not [n for n in store.child("roi-x3", "tte-10").names() if n == "manifest.json"]


def test_a_lock_left_in_a_dataset_folder_by_a_killed_pull_does_not_block_a_push(tmp_path, built_dataset):
    # A pull of one dataset locks that folder; SIGKILLed, it leaves the (unlocked) file behind.
    import shutil

    src = tmp_path / "src"
    shutil.copytree(built_dataset, src)
    ds = src / "roi-x3" / "tte-20"
    (ds / LOCK_FILE).write_bytes(Holder("h", 1, "x", command="pull").to_bytes())
    r = cli("verify", str(ds))
    assert r.returncode == 0, r.stdout + r.stderr
    r = cli("push", str(src), str(tmp_path / "dst"), "-q")
    assert r.returncode == 0, r.stderr
    assert not (tmp_path / "dst" / LOCK_FILE).exists()
