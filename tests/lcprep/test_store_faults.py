"""An object store that stops answering, or dies, in the middle of a push: time-outs and retries
(lcprep.io.urls.io_options) end the command in one line naming the object, with no traceback of
the client libraries before it, and a later push completes. A web server that fails the first
requests is retried with backoff (lcprep.io.urls.HttpRetries) until it answers."""

# ruff: noqa: F811  (the loopback server fixtures are imported, then requested by name)

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path
from urllib.parse import urlparse

import pytest
from servers import FaultyProxy, http_server, s3_bucket, s3_server, tree_bytes, write_tiny_dataset  # noqa: F401

from lcprep.errors import ConfigError
from lcprep.io import urls


@pytest.fixture
def tiny(tmp_path: Path) -> Path:
    out = tmp_path / "out"
    write_tiny_dataset(out)
    return out


def _push(src: Path, url: str, endpoint: str, timeout: float = 0.5,
          retries: int = 1) -> tuple[subprocess.CompletedProcess, float]:
    env = {**os.environ, "AWS_ENDPOINT_URL": endpoint, urls.IO_TIMEOUT_ENV: str(timeout),
           urls.IO_RETRIES_ENV: str(retries)}
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "lcprep", "push", str(src), url, "-q"], env=env,
                       capture_output=True, text=True, timeout=120)
    return r, time.monotonic() - t0


def _one_clean_line(r: subprocess.CompletedProcess) -> str:
    assert r.returncode != 0
    lines = r.stderr.splitlines()
    assert len(lines) == 1, r.stderr
    for noise in ("Traceback", "Unclosed", "Task exception", "aiohttp", "Exception ignored"):
        assert noise not in r.stderr, r.stderr
    return lines[0]


@pytest.mark.parametrize("mode", ["stall", "die"])
def test_a_store_that_stops_answering_mid_push_is_one_line_naming_the_object(tiny, s3_bucket, s3_server, mode):
    proxy = FaultyProxy(urlparse(s3_server).port, fault_at=3, mode=mode)
    try:
        url = f"{s3_bucket}/lc"
        r, seconds = _push(tiny, url, proxy.url)
        line = _one_clean_line(r)
        assert line.startswith(f"lcprep: error: {url}/roi-x3/tte-20/"), line  # names the object
        assert "did not answer" in line and "2 attempt(s)" in line, line
        assert seconds < 60  # time-outs of 0.5 s, one retry each: never the minutes of a hang
        assert proxy.faulty.is_set()
    finally:
        proxy.close()
    # Through the store itself, the push completes and resumes from what was uploaded.
    r, _ = _push(tiny, url, s3_server)
    assert r.returncode == 0, r.stderr


def test_a_stalled_store_is_retried_before_giving_up(tiny, s3_bucket, s3_server):
    port = urlparse(s3_server).port
    sent = {}
    for retries in (0, 2):
        proxy = FaultyProxy(port, fault_at=1, mode="stall")
        try:
            r, _ = _push(tiny, f"{s3_bucket}/r{retries}", proxy.url, timeout=0.3, retries=retries)
            assert f"{retries + 1} attempt(s)" in _one_clean_line(r)
            assert proxy.drained()  # the exited push's every attempt has reached the proxy's reader
            sent[retries] = proxy.puts
        finally:
            proxy.close()
    assert sent[2] == sent[0] + 2  # each retry sends the stalled PUT again


def test_io_limits_come_from_the_environment_and_bad_values_are_one_line(monkeypatch):
    monkeypatch.setenv(urls.IO_TIMEOUT_ENV, "2.5")
    monkeypatch.setenv(urls.IO_RETRIES_ENV, "7")
    assert urls.io_limits() == (2.5, 7)
    s3 = urls.io_options("s3")["config_kwargs"]
    assert (s3["connect_timeout"], s3["read_timeout"], s3["retries"]) == (
        2.5, 2.5, {"mode": "standard", "max_attempts": 8})
    timeout = urls.io_options("https")["client_kwargs"]["timeout"]
    assert (timeout.sock_connect, timeout.sock_read) == (2.5, 2.5)
    for bad in ("0", "-1", "soon"):
        monkeypatch.setenv(urls.IO_TIMEOUT_ENV, bad)
        with pytest.raises(ConfigError, match=urls.IO_TIMEOUT_ENV):
            urls.io_limits()


def test_storage_options_win_over_the_defaults(s3_server):
    fs, _ = urls.filesystem("s3://b/x", {"config_kwargs": {"read_timeout": 99}})
    assert fs.retries == 1  # s3fs's own loop off: botocore retries
    merged = urls._with_io_options("s3://b/x", {"config_kwargs": {"read_timeout": 99}})
    assert merged["config_kwargs"]["read_timeout"] == 99 and merged["config_kwargs"]["connect_timeout"] > 0


def _pull(url: str, dest: Path, timeout: float = 2.0, retries: int = 4) -> subprocess.CompletedProcess:
    env = {**os.environ, urls.IO_TIMEOUT_ENV: str(timeout), urls.IO_RETRIES_ENV: str(retries)}
    return subprocess.run([sys.executable, "-m", "lcprep", "pull", url, str(dest), "-q"], env=env,
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("fail_with", ["close", "503"])
def test_a_web_server_that_fails_the_first_requests_is_retried_until_it_answers(http_server, tmp_path, fail_with):
    write_tiny_dataset(http_server.root / "out")
    proxy = FaultyProxy(urlparse(http_server.url).port, fault_at=10**9, fail_first=3, fail_with=fail_with)
    try:
        r = _pull(f"{proxy.url}/out", tmp_path / "got", retries=3)
        assert r.returncode == 0, r.stderr
        assert proxy.failed == 3 and proxy.requests > 3
    finally:
        proxy.close()
    assert tree_bytes(tmp_path / "got") == tree_bytes(http_server.root / "out")


def test_a_web_server_that_keeps_failing_is_one_line_naming_the_object_and_the_attempts(http_server, tmp_path):
    write_tiny_dataset(http_server.root / "out")
    for retries in (0, 2):
        proxy = FaultyProxy(urlparse(http_server.url).port, fault_at=10**9, fail_first=10**9, fail_with="503")
        try:
            r = _pull(f"{proxy.url}/out", tmp_path / f"got{retries}", retries=retries)
            line = _one_clean_line(r)
            assert line == (f"lcprep: error: {proxy.url}/out/manifest.json: the store answered 503 Service Unavailable "
                            f"to {retries + 1} attempt(s) with backoff (set {urls.IO_RETRIES_ENV})"), line
            assert proxy.requests == retries + 1  # bounded: the first object, tried retries + 1 times, then stop
        finally:
            proxy.close()
    # A connection closed every time: the same, as "did not answer".
    proxy = FaultyProxy(urlparse(http_server.url).port, fault_at=10**9, fail_first=10**9, fail_with="close")
    try:
        line = _one_clean_line(_pull(f"{proxy.url}/out", tmp_path / "got", retries=1))
        assert line.startswith(f"lcprep: error: {proxy.url}/out/manifest.json: the store did not answer ("), line
        assert "2 attempt(s) with backoff" in line, line
        assert 2 <= proxy.requests <= 4  # lcprep's 2, and aiohttp may resend once on a dropped connection
    finally:
        proxy.close()
    assert not list(tmp_path.glob("got*/**/*.tar"))  # nothing fetched


def test_a_body_cut_off_after_the_answer_started_is_fetched_again(http_server, tmp_path, monkeypatch):
    # The request-level retries cannot see a body that breaks off; fetch starts the copy again.
    (http_server.root / "blob").write_bytes(b"x" * 5000)
    import hashlib

    calls = []
    real = urls.open_url

    class Cut:
        def __init__(self, f):
            self.f = f

        def read(self, n=-1):
            raise ConnectionResetError("connection reset mid-body")

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.f.close()

    def flaky(url, storage_options=None):
        calls.append(url)
        f = real(url, storage_options)
        return Cut(f) if len(calls) <= 2 else f

    monkeypatch.setattr(urls, "open_url", flaky)
    monkeypatch.setenv(urls.IO_RETRIES_ENV, "2")
    sha = hashlib.sha256(b"x" * 5000).hexdigest()
    dest = urls.fetch(f"{http_server.url}/blob", tmp_path / "blob", sha256=sha, size=5000)
    assert dest.read_bytes() == b"x" * 5000 and len(calls) == 3
    calls.clear()
    monkeypatch.setenv(urls.IO_RETRIES_ENV, "1")
    with pytest.raises(urls.RemoteError,
                       match=r"/blob: the store did not answer \(ConnectionResetError: .*2 attempt\(s\)"):
        urls.fetch(f"{http_server.url}/blob", tmp_path / "blob2", sha256=sha, size=5000)
    assert not (tmp_path / "blob2").exists() and len(calls) == 2
