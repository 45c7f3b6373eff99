"""Hostile shards for tests and benchmarks/bench_bombs.py: samples whose every byte is valid
where a sha256 is concerned (the manifest vouches for them) but whose content is a bomb or a lie.

Each maker takes the members of a good sample (member type -> bytes, as the safe tar reader
returns them) and returns the members of a bad one; ``rewrite_shard`` puts them into a shard and
``vouch`` updates the manifest's size and sha256 so that only the content checks stand between
the reader and the bomb.
"""

from __future__ import annotations

import hashlib
import io
import json
import struct
import tarfile
import zlib
from collections.abc import Callable
from pathlib import Path

import numpy as np

Members = dict[str, bytes]


def read_samples(shard: Path) -> list[tuple[str, list[tuple[str, bytes]]]]:
    """(key, [(member type, bytes)]) in tar order."""
    out: list[tuple[str, list[tuple[str, bytes]]]] = []
    with tarfile.open(shard) as tf:
        for m in tf:
            key, ext = m.name.split(".", 1)
            data = tf.extractfile(m).read()  # type: ignore[union-attr]
            if not out or out[-1][0] != key:
                out.append((key, []))
            out[-1][1].append((ext, data))
    return out


def _header(name: str, size: int) -> bytes:
    info = tarfile.TarInfo(name)
    info.size, info.mode, info.mtime = size, 0o444, 0
    return info.tobuf(format=tarfile.USTAR_FORMAT)


def tar_of(samples: list[tuple[str, list[tuple[str, bytes]]]], extra: bytes = b"") -> bytes:
    """A plain tar of the samples' members; ``extra`` (raw tar blocks) goes before the end blocks."""
    buf = io.BytesIO()
    for key, members in samples:
        for ext, data in members:
            buf.write(_header(f"{key}.{ext}", len(data)))
            buf.write(data + b"\0" * (-len(data) % 512))
    buf.write(extra)
    buf.write(b"\0" * 1024)
    return buf.getvalue()


def sparse_member(name: str, real_size: int, stored: bytes = b"x" * 512) -> bytes:
    """Raw tar blocks of an old-GNU sparse member: ``stored`` bytes in the tar that a reader
    expands to ``real_size`` bytes (holes read as zeros). Python's tarfile reads these."""
    info = tarfile.TarInfo(name)
    info.size, info.mode, info.mtime, info.type = len(stored), 0o444, 0, tarfile.GNUTYPE_SPARSE
    h = bytearray(info.tobuf(format=tarfile.GNU_FORMAT))
    h[386:398] = tarfile.itn(real_size - len(stored), 12, tarfile.GNU_FORMAT)  # data at the end
    h[398:410] = tarfile.itn(len(stored), 12, tarfile.GNU_FORMAT)
    h[482] = 0
    h[483:495] = tarfile.itn(real_size, 12, tarfile.GNU_FORMAT)
    h[148:156] = b" " * 8
    h[148:156] = b"%06o\0 " % sum(h[:512])
    return bytes(h[:512]) + stored + b"\0" * (-len(stored) % 512)


def rewrite_shard(dataset: Path, shard: str, change: Callable[[str, Members], Members | None],
                  extra: bytes = b"") -> None:
    """Apply ``change(key, members)`` to every sample of a shard (None keeps it) and vouch."""
    path = dataset / shard
    samples = []
    for key, members in read_samples(path):
        new = change(key, dict(members))
        samples.append((key, list((new if new is not None else dict(members)).items())))
    path.write_bytes(tar_of(samples, extra))
    vouch(dataset)


def vouch(dataset: Path) -> None:
    """Make the manifest vouch for the shards as they are now (size and sha256)."""
    mpath = dataset / "manifest.json"
    m = json.loads(mpath.read_text())
    for sh in m["shards"]:
        h, n = hashlib.sha256(), 0
        with open(dataset / sh["file"], "rb") as f:  # in chunks: a benchmark shard may be GBs
            while chunk := f.read(1 << 20):
                h.update(chunk)
                n += len(chunk)
        sh["bytes"], sh["sha256"] = n, h.hexdigest()
    mpath.write_text(json.dumps(m, indent=1, sort_keys=True))


# --------------------------------------------------------------------------- member bombs
def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def png_claiming(width: int, height: int, colour: int = 2, real: bool = False) -> bytes:
    """A PNG whose IHDR says width x height (8-bit, colour type ``colour``); with ``real`` its
    IDAT really inflates to that many zero rows (a decompression bomb: ~1000:1), else it holds a
    few bytes (a header lie, equally dangerous to a decoder that allocates from the header)."""
    channels = {0: 1, 2: 3}[colour]
    ihdr = struct.pack(">IIBBBBB", width, height, 8, colour, 0, 0, 0)
    if real:
        z = zlib.compressobj(9)
        row = b"\0" * (1 + width * channels)
        idat = b"".join(z.compress(row) for _ in range(height)) + z.flush()
    else:
        idat = zlib.compress(b"\0" * 64)
    return b"\x89PNG\r\n\x1a\n" + _png_chunk(b"IHDR", ihdr) + _png_chunk(b"IDAT", idat) + _png_chunk(b"IEND", b"")


def jpeg_claiming(jpeg: bytes, width: int, height: int) -> bytes:
    """A real JPEG with its frame header (SOF) patched to claim width x height."""
    b = bytearray(jpeg)
    i = 2
    while i < len(b):
        marker, length = b[i + 1], int.from_bytes(b[i + 2:i + 4], "big")
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            b[i + 5:i + 7] = height.to_bytes(2, "big")
            b[i + 7:i + 9] = width.to_bytes(2, "big")
            return bytes(b)
        i += 2 + length
    raise ValueError("no SOF marker")


def npy_claiming(shape: tuple[int, ...], dtype: str = "|u1", data: bytes = b"\0" * 64) -> bytes:
    """A .npy whose header says ``shape`` of ``dtype`` and holds only ``data``."""
    header = repr({"descr": dtype, "fortran_order": False, "shape": shape}).encode()
    header += b" " * (-(len(header) + 11) % 64) + b"\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header + data


def pickled_npy() -> bytes:
    """An object-array .npy: loading it with allow_pickle=True would unpickle its payload."""
    buf = io.BytesIO()
    np.save(buf, np.array([{"x": 1}], dtype=object), allow_pickle=True)
    return buf.getvalue()


def deep_json(depth: int = 200_000) -> bytes:
    return b"[" * depth + b"]" * depth


def with_json(members: Members, **changes) -> Members:
    meta = json.loads(members["json"])
    meta.update(changes)
    return {**members, "json": json.dumps(meta).encode()}
