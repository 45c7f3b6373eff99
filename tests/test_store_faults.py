"""An object store that stops answering, or dies, in the middle of a push: time-outs and retries
(lcprep.io.urls.io_options) end the command in one line naming the object, with no traceback of
the client libraries before it, and a later push completes."""

# ruff: noqa: F811  (the loopback server fixtures are imported, then requested by name)

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path
from urllib.parse import urlparse

import pytest
from servers import FaultyProxy, s3_bucket, s3_server, write_tiny_dataset  # noqa: F401

from lcprep.errors import ConfigError
from lcprep.io import urls


@pytest.fixture
def tiny(tmp_path: Path) -> Path:
    out = tmp_path / "out"
    write_tiny_dataset(out)
    return out


def _push(src: Path, url: str, endpoint: str, timeout: float = 0.5, retries: int = 1) -> tuple[subprocess.CompletedProcess, float]:
    env = {**os.environ, "AWS_ENDPOINT_URL": endpoint, urls.IO_TIMEOUT_ENV: str(timeout), urls.IO_RETRIES_ENV: str(retries)}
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
            time.sleep(0.2)  # the last attempt's bytes reach the proxy's reader
            sent[retries] = proxy.puts
        finally:
            proxy.close()
    assert sent[2] == sent[0] + 2  # each retry sends the stalled PUT again


def test_io_limits_come_from_the_environment_and_bad_values_are_one_line(monkeypatch):
    monkeypatch.setenv(urls.IO_TIMEOUT_ENV, "2.5")
    monkeypatch.setenv(urls.IO_RETRIES_ENV, "7")
    assert urls.io_limits() == (2.5, 7)
    s3 = urls.io_options("s3")["config_kwargs"]
    assert (s3["connect_timeout"], s3["read_timeout"], s3["retries"]) == (2.5, 2.5, {"mode": "standard", "max_attempts": 8})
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
