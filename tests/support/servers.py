"""Loopback servers for tests, started and stopped by the tests themselves.

- ``s3_server``: moto's S3 server (``ThreadedMotoServer``) on 127.0.0.1 at a free port, reached
  through s3fs with dummy keys and ``AWS_ENDPOINT_URL`` set for the session (:func:`moto_s3`,
  which the benchmarks use too).
- ``s3_bucket``: a fresh bucket per test, as ``s3://name``.
- ``http_server``: a plain ``http.server`` serving a temporary folder on 127.0.0.1.
- :class:`FaultyProxy`: a TCP proxy on 127.0.0.1 in front of another loopback server that, at
  the N-th PUT request, stops answering (connections stay open, nothing comes back) or dies
  (every connection closed, new ones refused): a stalled or killed object store; or that fails
  the first N requests (``fail_first``: the connection closed unanswered, or a 503) and then
  forwards: a store that is briefly down.

Also: :func:`write_tiny_dataset`, a few real samples packed per the dataset contract (shards,
samples.jsonl, manifest.json, build.json) through lcprep.format.sample and lcprep.format.store, small enough
to push and pull in milliseconds.

Use with ``from servers import http_server, s3_bucket, s3_server`` (fixtures by name).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import itertools
import logging
import os
import socket
import tarfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from functools import partial
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import numpy as np
import pytest

from lcprep.config import BuildConfig
from lcprep.format.manifest import ShardEntry
from lcprep.format.names import dataset_name, shard_name
from lcprep.format.records import written_row
from lcprep.format.sample import encode_sample, quantise_flow
from lcprep.format.store import write_build_json, write_manifest


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def moto_s3() -> Iterator[str]:
    """A moto S3 server on loopback with the AWS environment pointing at it until the block ends
    (dummy keys, ``AWS_ENDPOINT_URL``); yields its endpoint URL. The tests' ``s3_server`` fixture
    and the benchmarks both run their S3 through this."""
    import s3fs
    from moto.server import ThreadedMotoServer

    logging.getLogger("werkzeug").setLevel(logging.ERROR)  # one request log line per call otherwise
    port = free_port()
    server = ThreadedMotoServer(ip_address="127.0.0.1", port=port, verbose=False)
    server.start()
    endpoint = f"http://127.0.0.1:{port}"
    names = ("AWS_PROFILE", "AWS_SESSION_TOKEN", "AWS_ENDPOINT_URL_S3", "AWS_ACCESS_KEY_ID", "AWS_SECRET_ACCESS_KEY",
             "AWS_DEFAULT_REGION", "AWS_ENDPOINT_URL")
    saved = {name: os.environ.get(name) for name in names}
    for name in names[:3]:
        os.environ.pop(name, None)
    os.environ.update(AWS_ACCESS_KEY_ID="testing", AWS_SECRET_ACCESS_KEY="testing", AWS_DEFAULT_REGION="us-east-1",
                      AWS_ENDPOINT_URL=endpoint)
    s3fs.S3FileSystem.clear_instance_cache()  # an instance made before would talk to AWS
    try:
        yield endpoint
    finally:
        s3fs.S3FileSystem.clear_instance_cache()
        server.stop()
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


@pytest.fixture(scope="session")
def s3_server() -> Iterator[str]:
    """Endpoint URL of a moto S3 server on loopback; AWS env points at it for the session."""
    pytest.importorskip("s3fs")
    pytest.importorskip("moto.server")
    with moto_s3() as endpoint:
        yield endpoint


_buckets = itertools.count()


@pytest.fixture
def s3_bucket(s3_server: str) -> str:
    import s3fs

    name = f"lcprep-test-{next(_buckets)}"
    s3fs.S3FileSystem(anon=False).mkdir(name)
    return f"s3://{name}"


class _QuietHandler(SimpleHTTPRequestHandler):
    timeout = 10  # a stuck client cannot hold a server thread forever

    def log_message(self, format, *args):  # noqa: A002 - signature of the base class
        pass


@dataclass
class HttpServer:
    root: Path  # folder served
    url: str  # http://127.0.0.1:PORT


@pytest.fixture
def http_server(tmp_path: Path) -> Iterator[HttpServer]:
    root = tmp_path / "www"
    root.mkdir()
    server = ThreadingHTTPServer(("127.0.0.1", 0), partial(_QuietHandler, directory=str(root)))
    server.daemon_threads = True
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    thread.start()
    try:
        yield HttpServer(root, f"http://127.0.0.1:{server.server_address[1]}")
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=5)


class FaultyProxy:
    """Forwards 127.0.0.1:port to 127.0.0.1:upstream until the ``fault_at``-th request that starts
    with ``PUT``; that request is never forwarded, and from then on the proxy either holds every
    connection open without a byte of answer (``mode="stall"``: requests are still read, and PUTs
    counted in ``puts``, so a test can count the client's attempts) or closes them all and stops
    listening (``mode="die"``). Threads are daemons, every wait is bounded, ``close`` ends it all.

    ``fail_first=N``: the first N requests (any method; counted in ``failed``, all requests in
    ``requests``) are never forwarded: their connection is closed without an answer
    (``fail_with="close"``) or answered ``503 Service Unavailable`` and closed (``"503"``).
    Pass a ``fault_at`` beyond the test's PUTs to have only this fault.
    """

    METHODS = (b"GET ", b"HEAD ", b"PUT ", b"POST ", b"DELETE ", b"OPTIONS ")

    def __init__(self, upstream: int, fault_at: int = 1, mode: str = "stall", fail_first: int = 0,
                 fail_with: str = "close"):
        assert mode in ("stall", "die") and fail_with in ("close", "503")
        self.upstream, self.fault_at, self.mode = upstream, fault_at, mode
        self.fail_first, self.fail_with = fail_first, fail_with
        self.failed = 0
        self.requests = 0
        self.puts = 0
        self._reading = 0  # client connections whose requests are still being read
        self.faulty = threading.Event()
        self.closed = threading.Event()
        self._lock = threading.Lock()
        self._socks: list[socket.socket] = []
        self._listener = socket.create_server(("127.0.0.1", 0))
        self._listener.settimeout(0.05)
        self.port = self._listener.getsockname()[1]
        self.url = f"http://127.0.0.1:{self.port}"
        threading.Thread(target=self._accept, daemon=True).start()

    def _keep(self, sock: socket.socket) -> None:
        with self._lock:
            self._socks.append(sock)

    def _accept(self) -> None:
        while not self.closed.is_set():
            if self.faulty.is_set() and self.mode == "die":
                self._listener.close()
                return
            try:
                client, _ = self._listener.accept()
            except (TimeoutError, OSError):
                continue
            self._keep(client)
            with self._lock:
                self._reading += 1  # before its thread starts: drained() never sees a gap
            if self.faulty.is_set():  # stalled: accepted, read, never answered
                threading.Thread(target=self._pipe, args=(client, None, True), daemon=True).start()
                continue
            upstream = socket.create_connection(("127.0.0.1", self.upstream), timeout=10)
            self._keep(upstream)
            threading.Thread(target=self._pipe, args=(client, upstream, True), daemon=True).start()
            threading.Thread(target=self._pipe, args=(upstream, client, False), daemon=True).start()

    def _pipe(self, src: socket.socket, dst: socket.socket | None, requests: bool) -> None:
        try:
            self._pipe_until_done(src, dst, requests)
        finally:
            if requests:
                with self._lock:
                    self._reading -= 1

    def drained(self, seconds: float = 30) -> bool:
        """Whether, within ``seconds``, every connection a client opened was accepted and read to
        its end (for a client that has exited: every request it sent is counted)."""
        import select

        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            with self._lock:
                reading = self._reading
            try:
                pending = bool(select.select([self._listener], [], [], 0)[0])
            except (OSError, ValueError):
                pending = False
            if not reading and not pending:
                return True
            time.sleep(0.02)
        return False

    def _pipe_until_done(self, src: socket.socket, dst: socket.socket | None, requests: bool) -> None:
        try:
            src.settimeout(0.1)
        except OSError:
            return  # closed by a fault already
        while not self.closed.is_set():
            if self.faulty.is_set():
                if self.mode == "die":
                    self._kill_all()
                    return
                if not requests:
                    return  # stall: no byte of answer ever again; the sockets stay open
            try:
                data = src.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            if not data:
                return
            if requests and data.startswith(self.METHODS):
                with self._lock:
                    self.requests += 1
                    fail = self.failed < self.fail_first
                    self.failed += fail
                if fail:
                    with contextlib.suppress(OSError):
                        if self.fail_with == "503":
                            src.sendall(b"HTTP/1.1 503 Service Unavailable\r\nContent-Length: 0\r\n"
                                        b"Connection: close\r\n\r\n")
                        src.shutdown(socket.SHUT_RDWR)
                    for sock in (src, dst):
                        if sock is not None:
                            with contextlib.suppress(OSError):
                                sock.close()
                    return
            if requests and data.startswith(b"PUT "):
                with self._lock:
                    self.puts += 1
                    hit = self.puts >= self.fault_at
                if hit:
                    self.faulty.set()
            if self.faulty.is_set() or dst is None:
                continue  # read and dropped
            try:
                dst.sendall(data)
            except OSError:
                return

    def _kill_all(self) -> None:
        with self._lock:
            socks, self._socks = self._socks, []
        for sock in socks:
            with contextlib.suppress(OSError):
                sock.close()

    def close(self) -> None:
        self.closed.set()
        self._kill_all()
        with contextlib.suppress(OSError):
            self._listener.close()


# ----------------------------------------------------------------------------- tiny datasets


def tar_bytes(members: list[tuple[str, bytes]]) -> bytes:
    """A plain tar of (name, data) members, laid out as webdataset's TarWriter does (fixed mtime)."""
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w", format=tarfile.USTAR_FORMAT) as tf:
        for name, data in members:
            info = tarfile.TarInfo(name)
            info.size = len(data)
            info.mode = 0o444
            info.mtime = 0
            tf.addfile(info, io.BytesIO(data))
    return buf.getvalue()


def tiny_sample(key: str, label: int, split: str, n: int = 3, size: int = 8) -> dict:
    rng = np.random.default_rng(int(hashlib.sha256(key.encode()).hexdigest()[:8], 16))
    rgb = rng.integers(0, 256, (n, size, size, 3), dtype=np.uint8)
    flow = quantise_flow(rng.normal(0, 2, (n - 1, size, size, 2)).astype(np.float32), 20.0)
    from lctrain_fixtures import sample_meta  # no torch there

    meta = sample_meta(key, label, split, n, size, last=100 + int(key[-6:]), rgb_codec="png")
    return encode_sample(key, rgb, flow, label, meta, rgb_codec="png")


def write_tiny_dataset(out: Path, counts: dict[str, int] | None = None, per_shard: int = 2,
                       scale: int = 3, tte: int = 20) -> Path:
    """Write a build root ``out`` holding one dataset (``roi-x3/tte-20``); returns the dataset folder."""
    counts = counts or {"train": 5, "val": 2}
    config = BuildConfig(scales=(scale,), ttes=(tte,), size=8, horizon=3, rgb_codec="png")
    name = dataset_name(scale, tte)
    ds = out / name
    ds.mkdir(parents=True, exist_ok=True)
    shards, rows = [], []
    for split, n in counts.items():
        keys = [f"r1d{1 if split == 'train' else 2}-v{i:06d}-en-f{100 + i:06d}" for i in range(n)]
        for index, start in enumerate(range(0, n, per_shard)):
            file = shard_name(split, index)
            members = []
            for k in keys[start:start + per_shard]:
                label = int(k[-1]) % 3
                sample = tiny_sample(k, label, split)
                members += [(f"{k}.{ext}", data) for ext, data in sorted(sample.items()) if ext != "__key__"]
                rows.append(written_row(k, split, label, file))
            (ds / file).write_bytes(tar_bytes(members))
            shards.append(ShardEntry.of_file(ds / file, split, len(keys[start:start + per_shard])))
    versions = {"lcprep": "test", "python": "3", "numpy": "2", "opencv": "5", "webdataset": "1"}
    write_manifest(ds, config=config, scale=scale, tte=tte, inputs=[], shards=shards, rows=rows,
                      versions_=versions)
    write_build_json(out, config, [], [name], versions_=versions)
    return ds


def tree_bytes(root: Path) -> dict[str, bytes]:
    """Every regular file under ``root`` (relative posix path -> bytes), hidden files excluded."""
    return {
        p.relative_to(root).as_posix(): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and not any(part.startswith(".") for part in p.relative_to(root).parts)
    }

