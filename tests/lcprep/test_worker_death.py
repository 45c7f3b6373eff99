"""A SIGKILLed build leaves nothing running: its workers die with it (lcprep.engine.local.die_with_parent),
in the unit phase and in the packing phase; a resume then gives the uninterrupted build's bytes."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lcprep.build import build
from lcprep.config import BuildConfig

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc to list processes")

CFG = BuildConfig(scales=(1, 3), ttes=(10,), horizon=10, nlc_stride=10, size=32)
ARGS = ["--roi", "x1,x3", "--tte", "10", "--horizon", "10", "--nlc-stride", "10", "--size", "32", "-q"]

# The build, with its packer paused before the second dataset (until killed): a kill that
# certainly lands in the packing phase, after one dataset is complete.
_PAUSE_IN_PACKING = """
import sys, time
from pathlib import Path
import lcprep.build.finish as b  # the packer as the build calls it, once per dataset
gate = Path(sys.argv[1])
pack = b.pack
calls = []
def paused(*args, **kwargs):
    calls.append(1)
    if len(calls) == 2:
        (gate / "packing").touch()
        time.sleep(60)
    return pack(*args, **kwargs)
b.pack = paused
from lcprep.cli import main
main(sys.argv[2:])
"""


def session_pids(sid: int) -> set[int]:
    """Processes of session ``sid`` (the killed build and whatever it started)."""
    pids = set()
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()  # after "pid (comm) "
        if fields[0] != "Z" and int(fields[3]) == sid:
            pids.add(int(d.name))
    return pids


def wait_until(cond, seconds: float = 60) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.01)
    return False


def tree(out: Path) -> dict[str, bytes]:
    return {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def reference(mini_root, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ref") / "out"
    build([mini_root], out, CFG, workers=1)
    return out


def _kill_and_check_nothing_runs(proc: subprocess.Popen) -> None:
    before = session_pids(proc.pid)
    assert len(before) >= 3, f"expected the build, 2 workers and more; found {before}"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert wait_until(lambda: not session_pids(proc.pid), 10), f"still running: {session_pids(proc.pid)}"


def _resume(mini_root: Path, out: Path) -> None:
    r = subprocess.run([sys.executable, "-m", "lcprep", "build", str(mini_root), "--out", str(out), *ARGS,
                        "--workers", "2", "--chunk-frames", "4", "--resume"], capture_output=True, text=True,
                        timeout=300)
    assert r.returncode == 0, r.stderr


def test_sigkill_in_the_unit_phase_leaves_no_worker_running(mini_root, reference, tmp_path):
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "lcprep", "build", str(mini_root), "--out", str(out), *ARGS,
                             "--workers", "2", "--chunk-frames", "4"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        units = out / ".work" / "units"
        assert wait_until(lambda: len(list(units.glob("*.json"))) >= 2 or proc.poll() is not None)
        assert proc.poll() is None, "the build finished before it could be killed"
        _kill_and_check_nothing_runs(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    committed = sorted(p.name for p in units.glob("*.json"))
    time.sleep(0.5)  # a worker left running would commit more units meanwhile
    assert sorted(p.name for p in units.glob("*.json")) == committed
    assert not (out / "build.json").exists()
    _resume(mini_root, out)
    assert tree(out) == tree(reference)


def test_sigkill_in_the_packing_phase_leaves_nothing_running(mini_root, reference, tmp_path):
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-c", _PAUSE_IN_PACKING, str(tmp_path), "build", str(mini_root),
                             "--out", str(out), *ARGS, "--workers", "2", "--chunk-frames", "4"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        assert wait_until(lambda: (tmp_path / "packing").exists() or proc.poll() is not None, 120)
        assert proc.poll() is None, "the build ended before its packing phase"
        # The pool is shut down once the units are done: the resource tracker may remain.
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        assert wait_until(lambda: not session_pids(proc.pid), 10), f"still running: {session_pids(proc.pid)}"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert len(list(out.glob("roi-x*/tte-*/manifest.json"))) == 1  # one dataset done, one not
    assert not (out / "build.json").exists()
    _resume(mini_root, out)
    assert tree(out) == tree(reference)


def test_a_worker_ends_when_its_parent_is_killed_before_the_pool_is_shut_down():
    # The engine alone, its parent a short-lived process that starts a pool and is SIGKILLed.
    code = (
        "import time\n"
        "from lcprep.engine.local import ProcessEngine\n"
        "for _ in ProcessEngine(2).map(time.sleep, [60] * 4):\n"
        "    pass\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], start_new_session=True)
    try:
        assert wait_until(lambda: len(session_pids(proc.pid)) >= 3)
        _kill_and_check_nothing_runs(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def _tree(pid: int) -> dict[int, tuple[int, str]]:
    """``pid``'s descendants (pid -> (start time, name)), by the parent links in /proc."""
    procs = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            fields = stat[stat.rindex(")") + 2 :].split()
            if fields[0] != "Z":
                procs[int(d.name)] = (int(fields[1]), int(fields[19]), stat[stat.index("(") + 1 : stat.rindex(")")])
    found: dict[int, tuple[int, str]] = {}
    frontier = [pid]
    while frontier:
        parent = frontier.pop()
        for child, (ppid, start, name) in procs.items():
            if ppid == parent and child not in found:
                found[child] = (start, name)
                frontier.append(child)
    return found


def _still_running(procs: dict[int, tuple[int, str]]) -> dict[int, str]:
    left = {}
    for pid, (start, name) in procs.items():
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()
        if fields[0] != "Z" and int(fields[19]) == start:
            left[pid] = name
    return left


@pytest.mark.ray
def test_sigkill_of_a_ray_build_leaves_no_process_of_its_ray_running(mini_root, tmp_path):
    pytest.importorskip("ray")
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "lcprep", "build", str(mini_root), "--out", str(out), *ARGS,
                             "--engine", "ray", "--workers", "2", "--chunk-frames", "4"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    ray_procs: dict[int, tuple[int, str]] = {}
    try:
        units = out / ".work" / "units"
        assert wait_until(lambda: len(list(units.glob("*.json"))) >= 2 or proc.poll() is not None, 180)
        assert proc.poll() is None, "the build finished before it could be killed"
        ray_procs = _tree(proc.pid)  # GCS, raylet, its agents and task workers, and the reaper
        names = {name for _, name in ray_procs.values()}
        assert {"gcs_server", "raylet"} <= names, names
        assert {"ray::DashboardA", "ray::RuntimeEnv"} & names, names  # the agents that outlived it (comm: 15 chars)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        assert wait_until(lambda: not _still_running(ray_procs) and not session_pids(proc.pid), 10), (
            f"still running: {_still_running(ray_procs)}, session: {session_pids(proc.pid)}")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for pid in _still_running(ray_procs):  # a failed test must not leave Ray behind either
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
    committed = sorted(p.name for p in units.glob("*.json"))
    time.sleep(0.5)
    assert sorted(p.name for p in units.glob("*.json")) == committed  # no task commits after the kill


# A driver that starts a child (which starts a grandchild that outlives it, as the raylet's
# agents do), gives the child to a reaper, then waits to be killed or says stop and exits.
_REAPED = """
import subprocess, sys, time
from lcprep.engine import reaper as ray_reaper
child = subprocess.Popen([sys.executable, "-c",
    "import subprocess, sys, time; "
    "subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)']); time.sleep(60)"])
reaper = ray_reaper.start(__import__("os").getpid(), [child.pid])
def has_child(pid):
    for d in __import__("os").listdir("/proc"):
        try:
            if d.isdigit() and open(f"/proc/{d}/stat").read().rsplit(")", 1)[1].split()[1] == str(pid):
                return True
        except (OSError, IndexError):
            pass
    return False
# The grandchild exists before the driver goes on (the reaper finds it from the child at its next
# refresh, or when it reaps: it grows its set from /proc before it kills); polled, not slept for.
deadline = time.monotonic() + 60
while not has_child(child.pid) and time.monotonic() < deadline:
    time.sleep(0.01)
print(child.pid, flush=True)
if sys.argv[1] == "stop":
    ray_reaper.stop(reaper)
    print("stopped", flush=True)
time.sleep(60)
"""


@pytest.mark.parametrize("end", ["killed", "stop"])
def test_the_reaper_kills_the_tree_when_its_driver_dies_and_nothing_after_stop(end):
    proc = subprocess.Popen([sys.executable, "-c", _REAPED, end], stdout=subprocess.PIPE, text=True,
                            start_new_session=True)
    tree = {}
    try:
        child = int(proc.stdout.readline())
        if end == "stop":
            assert proc.stdout.readline().strip() == "stopped"
        tree = _tree(proc.pid)
        assert child in tree and len(tree) == 3 - (end == "stop"), tree  # child, grandchild (and the reaper)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        if end == "killed":
            assert wait_until(lambda: not _still_running(tree), 10), _still_running(tree)
        else:
            time.sleep(1.5)
            assert set(_still_running(tree)) == set(tree)  # a clean end kills nothing
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for pid in _still_running(tree):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
