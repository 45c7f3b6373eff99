"""Locations: s3://, gs://, https://, file://, ``pipe:`` or a plain path, read through fsspec.

URL helpers (is_url, join, filesystem, open_url), sizes and digests, and :func:`fetch`, which
copies an object to a local file and checks its size and sha256 before it appears under its name.
Datasets at a URL are read by :mod:`lcprep.format.dataset`.

S3-compatible stores are configured the usual way (``AWS_ACCESS_KEY_ID``, ``AWS_SECRET_ACCESS_KEY``,
``AWS_ENDPOINT_URL`` for MinIO/Ceph/...), or with ``storage_options`` passed to fsspec.
"""

from __future__ import annotations

import asyncio
import hashlib
import os
import random
import subprocess
import time
from pathlib import Path
from typing import Any, BinaryIO

from fsspec.core import url_to_fs

from lcprep.errors import IntegrityError, LcprepError, MissingInputError, needs_extra
from lcprep.io.atomic import atomic_path

MAX_JSON_BYTES = 64 * 1024 * 1024  # a manifest of a million shards is ~150 MB; ours are far smaller
CHUNK = 1 << 20

class RemoteError(LcprepError):
    """A URL cannot be read or written (not found, refused, no permission)."""


def is_url(location: str | os.PathLike) -> bool:
    return "://" in str(location) or is_pipe(location)


def is_pipe(location: str | os.PathLike) -> bool:
    """``pipe:CMD``: WebDataset's convention for "the bytes a shell command prints" (the user's own
    command, e.g. ``pipe:curl -sf https://host/ds``; file names appended to it are checked safe)."""
    return str(location).startswith("pipe:")


def join(base: str | os.PathLike, *names: str) -> str:
    """Child of a URL or a path; URLs keep their scheme and always use ``/``."""
    if not is_url(base):
        return str(Path(base, *names))
    return "/".join([str(base).rstrip("/"), *[n.strip("/") for n in names]])


# Every request to a store has a time limit and is retried with backoff, so that a store that
# stops answering ends a command with one line naming the object instead of hanging it. Set by
# environment (the CLI has no storage options); a caller's storage_options win over them.
IO_TIMEOUT_ENV = "LCPREP_IO_TIMEOUT"  # seconds to connect, and to wait for each read
IO_RETRIES_ENV = "LCPREP_IO_RETRIES"  # retries after the first attempt
DEFAULT_IO_TIMEOUT = 60.0
DEFAULT_IO_RETRIES = 4


def io_limits() -> tuple[float, int]:
    """(time-out in seconds, retries) for requests to a store, from the environment."""
    from lcprep.errors import ConfigError

    try:
        timeout = float(os.environ.get(IO_TIMEOUT_ENV, DEFAULT_IO_TIMEOUT))
        retries = int(os.environ.get(IO_RETRIES_ENV, DEFAULT_IO_RETRIES))
    except ValueError:
        raise ConfigError(f"{IO_TIMEOUT_ENV} must be seconds and {IO_RETRIES_ENV} a whole number") from None
    if not timeout > 0 or retries < 0:
        raise ConfigError(f"{IO_TIMEOUT_ENV} must be > 0 and {IO_RETRIES_ENV} >= 0, got {timeout} and {retries}")
    return timeout, retries


def io_options(protocol: str) -> dict[str, Any]:
    """The time-out and retry options of an fsspec filesystem for ``protocol``.

    S3 (s3fs over aiobotocore): botocore's connect and read time-outs, and its ``standard`` retry
    mode (exponential backoff with jitter, on time-outs, dropped connections and throttling);
    s3fs's own retry loop (a class attribute, set on the instance by :func:`filesystem`) is set to
    one attempt so that the two do not multiply. HTTP (aiohttp):
    connect and read time-outs, and :class:`HttpRetries` as a client middleware (fsspec's HTTP
    filesystem does not retry by itself). Others: their defaults.
    """
    timeout, retries = io_limits()
    if protocol in ("s3", "s3a"):
        return {
            "config_kwargs": {
                "connect_timeout": timeout,
                "read_timeout": timeout,
                "retries": {"mode": "standard", "max_attempts": retries + 1},
            },
        }
    if protocol in ("http", "https"):
        import aiohttp

        return {"client_kwargs": {
            "timeout": aiohttp.ClientTimeout(total=None, sock_connect=timeout, sock_read=timeout),
            "middlewares": (HttpRetries(retries),),
        }}
    return {}


RETRY_BASE_SECONDS = 0.25  # first back-off; doubled after each failed attempt
RETRY_MAX_SECONDS = 10.0
RETRY_STATUSES = frozenset({408, 429, 500, 502, 503, 504})  # the store's answer says "try again"
IDEMPOTENT_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})


def backoff(attempt: int) -> float:
    """Seconds to wait after failed attempt number ``attempt`` (1, 2, ...): exponential, capped,
    with jitter (many readers hit by one outage do not come back in lockstep)."""
    return min(RETRY_MAX_SECONDS, RETRY_BASE_SECONDS * 2 ** (attempt - 1)) * random.uniform(0.5, 1.0)


class HttpRetries:
    """aiohttp client middleware: an idempotent request (GET, HEAD: whole objects and range reads)
    that gets no answer (refused or dropped connection, time-out) or a "try again" status
    (:data:`RETRY_STATUSES`) is sent again after :func:`backoff`, up to ``retries`` times.

    Other methods go through once: their body may be a stream already consumed, and lcprep never
    writes to a web server (``push`` refuses http). The error of the last attempt carries
    ``lcprep_attempts``, so :func:`as_lcprep_error` names the count and whole-object readers do not
    retry it again. A body cut off *after* the answer started is not seen here: the whole-object
    readers of this module retry it (:func:`_retrying`). aiohttp itself may resend a request once
    when a kept-alive connection turns out closed; that is below this count.
    """

    def __init__(self, retries: int):
        self.retries = int(retries)

    def __repr__(self) -> str:  # fsspec caches filesystems by the repr of their options
        return f"HttpRetries({self.retries})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, HttpRetries) and other.retries == self.retries

    def __hash__(self) -> int:
        return hash(("HttpRetries", self.retries))

    async def __call__(self, request, handler):
        import aiohttp

        if request.method not in IDEMPOTENT_METHODS:
            return await handler(request)
        attempt = 0
        while True:
            attempt += 1
            try:
                response = await handler(request)
            except (aiohttp.ClientConnectionError, asyncio.TimeoutError) as exc:
                if attempt > self.retries:
                    exc.lcprep_attempts = attempt  # type: ignore[attr-defined]
                    raise
            else:
                if response.status not in RETRY_STATUSES or attempt > self.retries:
                    if response.status in RETRY_STATUSES:
                        response.lcprep_attempts = attempt  # type: ignore[attr-defined]
                    return response
                response.release()
            await asyncio.sleep(backoff(attempt))


def _with_io_options(location: str, storage_options: dict | None) -> dict[str, Any]:
    from fsspec.core import split_protocol

    protocol = split_protocol(location)[0] or "file"
    options = io_options(protocol) if "::" not in location else {}
    for key, value in (storage_options or {}).items():
        if isinstance(value, dict) and isinstance(options.get(key), dict):
            options[key] = {**options[key], **value}
        else:
            options[key] = value
    return options


def _no_expect_continue(fs) -> None:
    """Uploads without ``Expect: 100-continue``: botocore adds it to every PUT with a file body,
    and aiohttp then waits for the store's "100 Continue" outside its read time-out, so a store
    that stops answering hung a push forever. Without it the body is sent at once and the wait for
    the answer is a read like any other (time-out, retry). The cost: a refused upload is refused
    after its body was sent rather than before."""
    try:
        from botocore.handlers import add_expect_header

        fs.s3.meta.events.unregister("before-call.s3", add_expect_header)  # fs.s3 makes the client, no request
    except Exception:  # noqa: BLE001 - another s3fs or botocore: keep its behaviour, time-outs still apply elsewhere
        pass


def filesystem(location: str | os.PathLike, storage_options: dict | None = None):
    """(fsspec filesystem, path inside it) for a URL or a local path, with time-outs and retries
    (:func:`io_options`)."""
    try:
        fs, path = url_to_fs(str(location), **_with_io_options(str(location), storage_options))
        if type(fs).__name__ == "S3FileSystem":
            fs.retries = 1  # botocore retries (io_options); s3fs's loop on top would multiply them
            _no_expect_continue(fs)
        return fs, path
    except (ImportError, ValueError) as exc:
        # fsspec raises ImportError for a scheme whose package (s3fs, gcsfs, aiohttp) is missing.
        scheme = str(location).partition("://")[0].lower()
        if isinstance(exc, ImportError) and scheme in _EXTRAS:
            package, extra = _EXTRAS[scheme]
            raise needs_extra(f"{location}: a {scheme}:// location", package, extra) from exc
        raise RemoteError(f"{location}: cannot open this kind of location: {exc}") from exc


# scheme -> (the package fsspec needs for it, the extra of pyproject.toml that installs it)
_EXTRAS = {"http": ("aiohttp", "http"), "https": ("aiohttp", "http"), "s3": ("s3fs", "s3")}


def is_local_fs(fs) -> bool:
    protocol = fs.protocol if isinstance(fs.protocol, tuple) else (fs.protocol,)
    return "file" in protocol or "local" in protocol


def is_http_fs(fs) -> bool:
    protocol = fs.protocol if isinstance(fs.protocol, tuple) else (fs.protocol,)
    return "http" in protocol or "https" in protocol


def _open_read(fs, path: str) -> BinaryIO:
    # Plain web servers often ignore Range; a streaming file (block_size=0) never needs it.
    kwargs: dict[str, Any] = {"block_size": 0} if is_http_fs(fs) else {}
    return fs.open(path, "rb", **kwargs)


class _PipeReader:
    """Read the standard output of a ``pipe:`` command; a failed command is an error on close."""

    def __init__(self, url: str):
        self.url = url
        self.proc = subprocess.Popen(url[len("pipe:"):], shell=True, stdout=subprocess.PIPE)

    def read(self, n: int = -1) -> bytes:
        return self.proc.stdout.read(n)

    def close(self, failed: bool = False) -> None:
        if self.proc.poll() is None and not failed:
            self.proc.stdout.read(1 << 20)  # tar padding a reader left; lets the command finish
        self.proc.stdout.close()
        if failed and self.proc.poll() is None:
            self.proc.kill()
        rc = self.proc.wait()
        if rc != 0 and not failed:
            raise RemoteError(f"{self.url}: the command exited with status {rc}")

    def __enter__(self) -> _PipeReader:
        return self

    def __exit__(self, exc_type, *exc) -> None:
        self.close(failed=exc_type is not None)


def open_url(url: str, storage_options: dict | None = None) -> BinaryIO:
    """A binary stream of the object at ``url`` (fsspec URL, local path or ``pipe:`` command)."""
    if is_pipe(url):
        return _PipeReader(str(url))  # type: ignore[return-value]
    fs, path = filesystem(url, storage_options)
    return _open_read(fs, path)


_UNANSWERED = {
    "ReadTimeoutError", "ConnectTimeoutError", "FSTimeoutError", "ServerTimeoutError", "TimeoutError",
    "EndpointConnectionError", "ConnectionClosedError", "ClientConnectorError", "ServerDisconnectedError",
    "ClientOSError", "ConnectionRefusedError", "ConnectionResetError",
}


def as_lcprep_error(url: str, exc: BaseException) -> LcprepError:
    """One line naming ``url`` for an error of any client library."""
    if isinstance(exc, LcprepError):
        return exc
    if isinstance(exc, FileNotFoundError):
        return MissingInputError(f"{url}: not found")
    if isinstance(exc, PermissionError):
        return RemoteError(f"{url}: permission denied ({exc})")
    first = (str(exc).strip().splitlines() or [""])[0][:200]
    timeout, retries = io_limits()
    attempts = getattr(exc, "lcprep_attempts", None) or retries + 1
    status = getattr(exc, "status", None)
    if type(exc).__name__ == "ClientResponseError" and status in RETRY_STATUSES:
        reason = getattr(exc, "message", "") or ""
        return RemoteError(
            f"{url}: the store answered {status} {reason}".rstrip() + f" to {attempts} attempt(s) with backoff "
            f"(set {IO_RETRIES_ENV})"
        )
    if _unanswered(exc):
        return RemoteError(
            f"{url}: the store did not answer ({type(exc).__name__}: {first}) within {timeout:g} s, "
            f"{attempts} attempt(s) with backoff (set {IO_TIMEOUT_ENV}, {IO_RETRIES_ENV})"
        )
    return RemoteError(f"{url}: {type(exc).__name__}: {first}")


def _unanswered(exc: BaseException) -> bool:
    return type(exc).__name__ in _UNANSWERED or isinstance(exc, TimeoutError | ConnectionError)


def _retrying(url: str, fs, read):
    """``read()`` (a whole-object read that starts from scratch each time: idempotent) retried
    with :func:`backoff` when a web server's answer broke off or stalled *after* it started, which
    the request-level retries of :class:`HttpRetries` cannot see. An error those retries already
    gave up on is not retried again (the attempts do not multiply). Other schemes: one call (their
    client retries; a body cut off there ends the command, and a rerun resumes)."""
    attempts = 1 + (io_limits()[1] if is_http_fs(fs) else 0)
    for attempt in range(1, attempts + 1):
        try:
            return read()
        except LcprepError:
            raise
        except Exception as exc:
            if attempt == attempts or hasattr(exc, "lcprep_attempts") or not _unanswered(exc):
                if attempt > 1 and not hasattr(exc, "lcprep_attempts"):
                    exc.lcprep_attempts = attempt  # type: ignore[attr-defined]
                raise
        time.sleep(backoff(attempt))
    raise AssertionError("unreachable")


def exists(url: str, storage_options: dict | None = None) -> bool:
    fs, path = filesystem(url, storage_options)
    try:
        if not is_local_fs(fs):
            fs.invalidate_cache(path)
        if is_http_fs(fs):
            # Not strict, fsspec calls any answer >= 400 "absent": a 503 would read as "not there".
            return bool(fs.exists(path, strict=True))
        return bool(fs.exists(path))
    except FileNotFoundError:
        return False
    except Exception as exc:  # network errors of any client library
        raise as_lcprep_error(url, exc) from exc


def remote_size(url: str, storage_options: dict | None = None) -> int | None:
    """Size in bytes of the object at ``url``, or None when it does not exist."""
    fs, path = filesystem(url, storage_options)
    try:
        if not is_local_fs(fs):
            fs.invalidate_cache(path)
        info = fs.info(path)
    except FileNotFoundError:
        return None
    except Exception as exc:
        raise as_lcprep_error(url, exc) from exc
    size = info.get("size")
    return None if size is None else int(size)


def read_capped(f: BinaryIO, max_bytes: int) -> bytes:
    """At most ``max_bytes + 1`` bytes of ``f``, read in chunks: memory grows with the bytes that
    came, never with the cap (``f.read(cap)`` allocates the whole cap first in CPython, which fails
    under an address-space limit such as ``ulimit -v``)."""
    parts: list[bytes] = []
    got = 0
    while got <= max_bytes:
        chunk = f.read(min(CHUNK, max_bytes + 1 - got))
        if not chunk:
            break
        parts.append(chunk)
        got += len(chunk)
    return b"".join(parts)


def read_bytes(url: str, max_bytes: int = MAX_JSON_BYTES, storage_options: dict | None = None) -> bytes:
    """The whole object at ``url``; more than ``max_bytes`` is an error, not a memory blow-up.

    Every reader of a file that may be hostile (manifests, indexes, build.json, labels) reads
    through this or :func:`read_capped`."""
    def read() -> bytes:
        with open_url(url, storage_options) as f:
            return read_capped(f, max_bytes)

    try:
        data = read() if is_pipe(url) else _retrying(url, filesystem(url, storage_options)[0], read)
    except Exception as exc:
        raise as_lcprep_error(url, exc) from exc
    if len(data) > max_bytes:
        raise IntegrityError(f"{url}: larger than the {max_bytes} bytes allowed for this file")
    return data


def file_digest(path: str | os.PathLike) -> tuple[int, str]:
    """(size, sha256 hex) of a local file."""
    h = hashlib.sha256()
    size = 0
    with open(path, "rb") as f:
        while chunk := f.read(CHUNK):
            h.update(chunk)
            size += len(chunk)
    return size, h.hexdigest()


def url_digest(url: str, storage_options: dict | None = None) -> tuple[int, str]:
    """(size, sha256 hex) of the object at ``url``, streamed."""
    def digest() -> tuple[int, str]:
        h = hashlib.sha256()
        size = 0
        with open_url(url, storage_options) as f:
            while chunk := f.read(CHUNK):
                h.update(chunk)
                size += len(chunk)
        return size, h.hexdigest()

    try:
        return digest() if is_pipe(url) else _retrying(url, filesystem(url, storage_options)[0], digest)
    except Exception as exc:
        raise as_lcprep_error(url, exc) from exc


def fetch(
    url: str,
    dest: str | os.PathLike,
    *,
    sha256: str,
    size: int,
    storage_options: dict | None = None,
    progress=None,
    check: bool = True,
) -> Path:
    """Copy ``url`` to ``dest`` and check it is exactly ``size`` bytes with digest ``sha256``.

    The copy goes to a temporary name beside ``dest`` and is renamed only once verified, so a
    half-fetched or tampered file never appears under the final name. ``progress`` (a tqdm bar or
    anything with ``update(n)``) is advanced by the bytes read. ``check=False`` keeps a file that
    does not match (at most ``size + 1`` bytes of it) for a checker that reports the difference.
    """
    dest = Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    # Checked inside the block: a copy that does not match raises there, and is removed unnamed.
    shown = [0]  # bytes the bar was advanced by, over every attempt
    with atomic_path(dest) as tmp:

        def copy() -> tuple[int, str]:
            # From the start each time: a retry rewrites the temp file (the bar moves on only
            # past what an earlier attempt showed).
            h = hashlib.sha256()
            got = 0
            with open(tmp, "wb") as out, open_url(url, storage_options) as f:
                while chunk := f.read(CHUNK):
                    got += len(chunk)
                    if got > size and not check:
                        chunk = chunk[: len(chunk) - (got - size - 1)]
                        got = size + 1
                        h.update(chunk)
                        out.write(chunk)
                        break
                    if got > size:
                        raise IntegrityError(
                            f"{url}: longer than the {size} bytes the manifest lists; refusing to use it"
                        )
                    h.update(chunk)
                    out.write(chunk)
                    if progress is not None and got > shown[0]:
                        progress.update(got - shown[0])
                        shown[0] = got
            return got, h.hexdigest()

        try:
            got, digest = copy() if is_pipe(url) else _retrying(url, filesystem(url, storage_options)[0], copy)
        except LcprepError:
            raise
        except Exception as exc:
            raise as_lcprep_error(url, exc) from exc
        if got != size and check:
            raise IntegrityError(f"{url}: {got} bytes, the manifest lists {size}; refusing to use it")
        if digest != sha256 and check:
            raise IntegrityError(
                f"{url}: sha256 {digest} does not match the manifest's {sha256}; refusing to use it"
            )
    return dest
