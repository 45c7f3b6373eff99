"""Read-only: the checkpoint container lctrain wrote before safetensors (format version 2).

``MAGIC (8 bytes) | header length (8 bytes, little-endian) | header (UTF-8 JSON) | padding | data``,
the header being ``{"format", "format_version", "tree", "arrays"}``: ``tree`` is the state with every
tensor or numpy array replaced by ``{"$tensor": i}`` / ``{"$ndarray": i}`` and ``arrays[i]`` its dtype,
shape, offset and byte count. Runs trained before the move still evaluate, predict and resume; their
next save is a safetensors file (:mod:`lctrain.fit.checkpoint`). This container had no digest, so damage
inside its tensor data is not detectable here; every size is still checked against the file before
anything is allocated.
"""

from __future__ import annotations

import json
import math
import struct
from typing import Any, BinaryIO

import numpy as np
import torch

from .state_tree import Bad, TreeDecoder

MAGIC = b"LCTCKPT\x00"
VERSION = 2
ALIGN = 64
MAX_HEADER_BYTES = 64 * 1024 * 1024

_TORCH_DTYPES = {
    str(d).removeprefix("torch."): d
    for d in (torch.float64, torch.float32, torch.float16, torch.bfloat16, torch.int64, torch.int32,
              torch.int16, torch.int8, torch.uint8, torch.bool, torch.complex64, torch.complex128)
}
_NUMPY_DTYPES = frozenset(
    np.dtype(t).str for t in ("<f8", "<f4", "<f2", "<i8", "<i4", "<i2", "|i1", "|u1", "<u2", "<u4", "<u8", "|b1")
)


def _int(v: Any, what: str, lo: int = 0, hi: int | None = None) -> int:
    if not isinstance(v, int) or isinstance(v, bool) or v < lo or (hi is not None and v > hi):
        raise Bad(f"{what} {v!r} is not an integer in [{lo}, {hi if hi is not None else 'inf'}]")
    return v


class _Decoder(TreeDecoder):
    def __init__(self, f: BinaryIO, arrays: Any, data_start: int, file_size: int):
        if not isinstance(arrays, list):
            raise Bad("'arrays' is not a list")
        self.f, self.metas, self.start, self.size = f, arrays, data_start, file_size
        self.used: set[int] = set()

    def _array(self, index: Any, kind: str) -> tuple[bytearray, str, list[int]]:
        i = _int(index, f"{kind} index", 0, len(self.metas) - 1)
        if i in self.used:
            raise Bad(f"array {i} is referenced twice")
        self.used.add(i)
        meta = self.metas[i]
        if not isinstance(meta, dict) or not isinstance(meta.get("shape"), list):
            raise Bad(f"arrays[{i}] has no shape")
        shape = [_int(d, f"arrays[{i}] dimension", 0, 2**40) for d in meta["shape"]]
        dtype = meta.get("dtype")
        if kind == "$tensor":
            if dtype not in _TORCH_DTYPES:
                raise Bad(f"arrays[{i}] tensor dtype {dtype!r} is not one lctrain writes")
            itemsize = _TORCH_DTYPES[dtype].itemsize
        else:
            if dtype not in _NUMPY_DTYPES:
                raise Bad(f"arrays[{i}] array dtype {dtype!r} is not one lctrain writes")
            itemsize = np.dtype(dtype).itemsize
        offset = _int(meta.get("offset"), f"arrays[{i}] offset", 0, self.size)
        nbytes = _int(meta.get("nbytes"), f"arrays[{i}] nbytes", 0, self.size)
        if nbytes != math.prod(shape) * itemsize:
            raise Bad(f"arrays[{i}] holds {nbytes} bytes, its shape {shape} of {dtype} needs "
                      f"{math.prod(shape) * itemsize}")
        if self.start + offset + nbytes > self.size:  # checked before allocating: the file bounds memory
            raise Bad(f"arrays[{i}] ends at byte {self.start + offset + nbytes}, "
                      f"past the end of the file ({self.size})")
        buf = bytearray(nbytes)
        self.f.seek(self.start + offset)
        if self.f.readinto(buf) != nbytes:
            raise Bad(f"arrays[{i}] is cut short")
        return buf, dtype, shape

    def tensor(self, body: Any) -> torch.Tensor:
        buf, dtype, shape = self._array(body, "$tensor")
        if not buf:
            return torch.empty(shape, dtype=_TORCH_DTYPES[dtype])
        return torch.frombuffer(buf, dtype=_TORCH_DTYPES[dtype]).reshape(shape)

    def ndarray(self, body: Any) -> np.ndarray:
        buf, dtype, shape = self._array(body, "$ndarray")
        return np.frombuffer(buf, dtype=np.dtype(dtype)).reshape(shape)


def read(f: BinaryIO, size: int, fmt: str, unsupported: type[Exception]) -> dict[str, Any]:
    """The state tree of a version-2 file open at byte 0 (its magic checked by the caller); any
    inconsistency raises :class:`Bad`, a version other than 2 raises ``unsupported``."""
    head = f.read(len(MAGIC) + 8)
    if len(head) < len(MAGIC) + 8:
        raise Bad("the header length is cut short")
    (n,) = struct.unpack("<Q", head[len(MAGIC):])
    if n > min(MAX_HEADER_BYTES, size - len(head)):
        raise Bad(f"header of {n} bytes in a file of {size}")
    try:
        header = json.loads(f.read(n))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise Bad(f"header is not JSON ({type(exc).__name__})") from None
    if not isinstance(header, dict):
        raise Bad("header is not a JSON object")
    if header.get("format") != fmt:
        raise Bad(f"format {str(header.get('format'))[:40]!r}")
    if header.get("format_version") != VERSION:
        raise unsupported(f"checkpoint format version {str(header.get('format_version'))[:20]}")
    start = -(-(len(head) + n) // ALIGN) * ALIGN
    state = _Decoder(f, header.get("arrays"), start, size).value(header.get("tree"))
    if not isinstance(state, dict) or state.get("format_version") != VERSION:
        raise Bad("its state is not an lctrain state")
    return state
