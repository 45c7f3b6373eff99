"""One build at a time per OUT (lcprep.lock): a lock file for folders, a lease object at a URL."""

# ruff: noqa: F811  (the loopback server fixtures are imported, then requested by name)

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from servers import s3_bucket, s3_server  # noqa: F401

from lcprep.build import build
from lcprep.config import BuildConfig
from lcprep.io.lock import LEASE_OBJECT, LOCK_FILE, FolderLock, Holder, LeaseLock, OutLocked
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
import lcprep.build as b
gate = Path(sys.argv[1])
claim = b.claim  # how lcprep.build claims OUT (lcprep.state.claim)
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
    lock = LeaseLock(store, ttl=0.4)
    lock.acquire()
    try:
        first = json.loads(store.read_bytes(LEASE_OBJECT))["expires"]
        deadline = time.monotonic() + 10
        while json.loads(store.read_bytes(LEASE_OBJECT))["expires"] == first and time.monotonic() < deadline:
            time.sleep(0.05)
        assert json.loads(store.read_bytes(LEASE_OBJECT))["expires"] > first
    finally:
        lock.release()


def test_build_to_a_url_held_by_another_build_is_refused(mini_root, s3_bucket):
    url = f"{s3_bucket}/out"
    store = open_store(url)
    store.write_bytes(LEASE_OBJECT, Holder("elsewhere", 42, "2026-12-15T12:00:00+00:00", "t", time.time() + 600).to_bytes())
    with pytest.raises(OutLocked, match="host elsewhere, pid 42"):
        build([mini_root], url, CFG, workers=1)
    assert store.names() == [LEASE_OBJECT]  # nothing else written


# A split-build task paused once it holds OUT (shared), until the test lets it go.
_PAUSED_TASK = """
import sys, time
from pathlib import Path
import lcprep.merge as m
gate = Path(sys.argv[1])
claim = m.claim  # how lcprep.merge's tasks claim OUT (lcprep.state.claim)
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
            assert r.returncode == 2 and r.stderr.count("\n") == 1 and "in use by another lcprep build" in r.stderr, r.stderr
    finally:
        (tmp_path / "go").touch()
        _, err = first.communicate(timeout=120)
    assert first.returncode == 0, err
    r = cli("merge", str(out))
    assert r.returncode == 0, r.stderr
    assert tree(out) == tree(ref)  # the lock file went with the merge
