"""Checkpoints: everything needed to continue training exactly, written atomically, holding no pickle.

A checkpoint holds the model parts, their optimisers (and AMP scalers), the epoch just finished,
the whole fit config, the dataset manifest's sha256, the metric history, the best score so far and
the RNG states, so ``--resume`` after epoch k computes the same weights as an uninterrupted run.

Checkpoints are shared between machines, so a checkpoint file is untrusted input. ``torch.load``
unpickles, and unpickling runs whatever code the file names (issue 12: a crafted ``.pt`` ran a
shell command before any check). This format holds no pickle at all, only JSON and raw tensor
bytes::

    MAGIC (8 bytes) | header length (8 bytes, little-endian) | header (UTF-8 JSON) | padding | data

The header is ``{"format", "format_version", "tree", "arrays"}``: ``tree`` is the state with every
tensor or numpy array replaced by ``{"$tensor": i}`` / ``{"$ndarray": i}`` and ``arrays[i]`` says
its dtype (from a fixed list of plain numeric types), shape, offset and byte count. Tuples, dicts
with non-string keys (optimiser state is keyed by parameter index) and non-finite floats are
tagged objects too, so a loaded state equals the saved one value for value and type for type.
Loading checks every size against the file before it allocates, so a hostile header cannot make
it allocate more than the file holds. A pickle-based file (``torch.save``) is refused in one line.
"""

from __future__ import annotations

import json
import math
import os
import random
import shutil
import struct
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import torch

from lcprep.errors import ConfigError, IntegrityError
from lcprep.io.atomic import atomic_path, atomic_write

FORMAT = "lctrain-checkpoint"
VERSION = 2  # 1 was torch.save (pickle); no longer read
MAGIC = b"LCTCKPT\x00"
ALIGN = 64  # tensor data starts on 64-byte boundaries (cheap, and friendly to mmap readers)
MAX_HEADER_BYTES = 64 * 1024 * 1024  # a full-size run's header is ~100 KB
MAX_DEPTH = 64  # the state nests 6 deep; a deeper tree is not ours

# Plain numeric dtypes only: nothing that could need an object constructor to rebuild.
_TORCH_DTYPES = {
    str(d).removeprefix("torch."): d
    for d in (torch.float64, torch.float32, torch.float16, torch.bfloat16, torch.int64, torch.int32,
              torch.int16, torch.int8, torch.uint8, torch.bool, torch.complex64, torch.complex128)
}
_NUMPY_DTYPES = frozenset(
    np.dtype(t).str for t in ("<f8", "<f4", "<f2", "<i8", "<i4", "<i2", "|i1", "|u1", "<u2", "<u4", "<u8", "|b1")
)
_PICKLE_SIGNS = (b"PK\x03\x04", b"\x80")  # torch.save's zip container; a bare pickle's PROTO opcode


def rng_state() -> dict[str, Any]:
    return {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}


def set_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])


# -- encoding ----------------------------------------------------------------------------------
class _Encoder:
    def __init__(self) -> None:
        self.arrays: list[tuple[dict[str, Any], bytes | memoryview]] = []
        self.offset = 0

    def _add(self, meta: dict[str, Any], data: bytes | memoryview) -> int:
        self.offset = -(-self.offset // ALIGN) * ALIGN
        meta["offset"], meta["nbytes"] = self.offset, len(data)
        self.offset += len(data)
        self.arrays.append((meta, data))
        return len(self.arrays) - 1

    def value(self, v: Any, where: str) -> Any:
        if v is None or isinstance(v, bool | str):
            return v
        if isinstance(v, int):
            return int(v)
        if isinstance(v, float):
            return float(v) if math.isfinite(v) else {"$float": repr(float(v))}
        if isinstance(v, np.generic) and not isinstance(v, np.object_):
            return self.value(v.item(), where)
        if isinstance(v, torch.Tensor):
            t = v.detach().cpu().contiguous()
            name = str(t.dtype).removeprefix("torch.")
            if name not in _TORCH_DTYPES:
                raise TypeError(f"{where}: tensor dtype {t.dtype} is not storable in a checkpoint")
            data = t.reshape(-1).view(torch.uint8).numpy().data if t.numel() else b""
            return {"$tensor": self._add({"dtype": name, "shape": list(t.shape)}, data)}
        if isinstance(v, np.ndarray):
            a = np.ascontiguousarray(v)
            if a.dtype.str not in _NUMPY_DTYPES:
                raise TypeError(f"{where}: array dtype {a.dtype} is not storable in a checkpoint")
            return {"$ndarray": self._add({"dtype": a.dtype.str, "shape": list(a.shape)}, a.tobytes())}
        if isinstance(v, tuple):
            return {"$tuple": [self.value(x, f"{where}[{i}]") for i, x in enumerate(v)]}
        if isinstance(v, list):
            return [self.value(x, f"{where}[{i}]") for i, x in enumerate(v)]
        if isinstance(v, dict):
            if all(isinstance(k, str) and not k.startswith("$") for k in v):
                return {k: self.value(x, f"{where}.{k}") for k, x in v.items()}
            return {"$dict": [[self.value(k, where), self.value(x, f"{where}.{k}")] for k, x in v.items()]}
        raise TypeError(f"{where}: a {type(v).__name__} is not storable in a checkpoint")


def encode(state: dict[str, Any]) -> tuple[bytes, list[tuple[dict[str, Any], bytes | memoryview]]]:
    """The header bytes and the (meta, data) of each array, offsets relative to the data start."""
    enc = _Encoder()
    tree = enc.value({"format": FORMAT, "format_version": VERSION, **state}, "state")
    header = {"format": FORMAT, "format_version": VERSION, "tree": tree, "arrays": [m for m, _ in enc.arrays]}
    # Insertion order, not sorted keys: a state_dict comes back in the order it was saved.
    return json.dumps(header, separators=(",", ":"), allow_nan=False).encode(), enc.arrays


def _write(f: BinaryIO, state: dict[str, Any]) -> None:
    header, arrays = encode(state)
    f.write(MAGIC + struct.pack("<Q", len(header)) + header)
    start = -(-(len(MAGIC) + 8 + len(header)) // ALIGN) * ALIGN
    pos = len(MAGIC) + 8 + len(header)
    for meta, data in arrays:
        at = start + meta["offset"]
        f.write(b"\0" * (at - pos))
        f.write(data)
        pos = at + meta["nbytes"]


def save(path: str | Path, state: dict[str, Any]) -> None:
    """Write the state to a temp name beside the target, then rename: readers never see half a file."""
    atomic_write(path, lambda f: _write(f, state))


def keep_as(src: str | Path, dst: str | Path) -> None:
    """Make dst the same checkpoint as src, atomically: a hard link where the filesystem allows
    (a full-size disjoint checkpoint is ~0.5 GB; the next save of src replaces src's name, not the
    linked file), else a copy."""
    src, dst = Path(src), Path(dst)
    with atomic_path(dst) as tmp:
        try:
            os.link(src, tmp)
        except OSError:
            shutil.copyfile(src, tmp)


# -- decoding ----------------------------------------------------------------------------------
class _Bad(Exception):
    """A header that is not one this module writes; becomes one IntegrityError line."""


def _int(v: Any, what: str, lo: int = 0, hi: int | None = None) -> int:
    if not isinstance(v, int) or isinstance(v, bool) or v < lo or (hi is not None and v > hi):
        raise _Bad(f"{what} {v!r} is not an integer in [{lo}, {hi if hi is not None else 'inf'}]")
    return v


class _Decoder:
    def __init__(self, f: BinaryIO, arrays: Any, data_start: int, file_size: int):
        if not isinstance(arrays, list):
            raise _Bad("'arrays' is not a list")
        self.f, self.metas, self.start, self.size = f, arrays, data_start, file_size
        self.used: set[int] = set()

    def _array(self, index: Any, kind: str) -> tuple[bytearray, str, list[int]]:
        i = _int(index, f"{kind} index", 0, len(self.metas) - 1)
        if i in self.used:
            raise _Bad(f"array {i} is referenced twice")
        self.used.add(i)
        meta = self.metas[i]
        if not isinstance(meta, dict) or not isinstance(meta.get("shape"), list):
            raise _Bad(f"arrays[{i}] has no shape")
        shape = [_int(d, f"arrays[{i}] dimension", 0, 2**40) for d in meta["shape"]]
        dtype = meta.get("dtype")
        if kind == "$tensor":
            if dtype not in _TORCH_DTYPES:
                raise _Bad(f"arrays[{i}] tensor dtype {dtype!r} is not one lctrain writes")
            itemsize = _TORCH_DTYPES[dtype].itemsize
        else:
            if dtype not in _NUMPY_DTYPES:
                raise _Bad(f"arrays[{i}] array dtype {dtype!r} is not one lctrain writes")
            itemsize = np.dtype(dtype).itemsize
        offset = _int(meta.get("offset"), f"arrays[{i}] offset", 0, self.size)
        nbytes = _int(meta.get("nbytes"), f"arrays[{i}] nbytes", 0, self.size)
        if nbytes != math.prod(shape) * itemsize:
            raise _Bad(f"arrays[{i}] holds {nbytes} bytes, its shape {shape} of {dtype} needs {math.prod(shape) * itemsize}")
        if self.start + offset + nbytes > self.size:  # checked before allocating: the file bounds memory
            raise _Bad(f"arrays[{i}] ends at byte {self.start + offset + nbytes}, past the end of the file ({self.size})")
        buf = bytearray(nbytes)
        self.f.seek(self.start + offset)
        if self.f.readinto(buf) != nbytes:
            raise _Bad(f"arrays[{i}] is cut short")
        return buf, dtype, shape

    def value(self, v: Any, depth: int = 0) -> Any:
        if depth > MAX_DEPTH:
            raise _Bad(f"the state nests deeper than {MAX_DEPTH}")
        if v is None or isinstance(v, bool | int | float | str):
            return v
        if isinstance(v, list):
            return [self.value(x, depth + 1) for x in v]
        if not isinstance(v, dict):
            raise _Bad(f"unexpected JSON value {type(v).__name__}")
        tags = [k for k in v if k.startswith("$")]
        if not tags:
            return {k: self.value(x, depth + 1) for k, x in v.items()}
        if len(v) != 1:
            raise _Bad(f"tagged object with keys {sorted(v)[:5]}")
        tag, body = tags[0], v[tags[0]]
        if tag == "$tensor":
            buf, dtype, shape = self._array(body, tag)
            if not buf:
                return torch.empty(shape, dtype=_TORCH_DTYPES[dtype])
            return torch.frombuffer(buf, dtype=_TORCH_DTYPES[dtype]).reshape(shape)
        if tag == "$ndarray":
            buf, dtype, shape = self._array(body, tag)
            return np.frombuffer(buf, dtype=np.dtype(dtype)).reshape(shape)
        if tag == "$tuple" and isinstance(body, list):
            return tuple(self.value(x, depth + 1) for x in body)
        if tag == "$dict" and isinstance(body, list):
            out: dict[Any, Any] = {}
            for pair in body:
                if not isinstance(pair, list) or len(pair) != 2:
                    raise _Bad("a $dict entry is not a [key, value] pair")
                key = self.value(pair[0], depth + 1)
                if not isinstance(key, int | str) or isinstance(key, bool):
                    raise _Bad(f"a $dict key is a {type(key).__name__}")
                out[key] = self.value(pair[1], depth + 1)
            return out
        if tag == "$float" and body in ("nan", "inf", "-inf"):
            return float(body)
        raise _Bad(f"unknown tag {tag!r}")


def load(path: str | Path) -> dict[str, Any]:
    """The state saved by :func:`save`. Anything else, and any inconsistency, is one IntegrityError
    line; a pickle-based file is refused without being unpickled."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such checkpoint")
    try:
        with open(path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            head = f.read(len(MAGIC) + 8)
            if not head.startswith(MAGIC):
                if head.startswith(_PICKLE_SIGNS):
                    raise IntegrityError(
                        f"{path}: a pickle-based checkpoint (torch.save); lctrain refuses to unpickle "
                        f"checkpoints because unpickling can run code: train it again with this lctrain"
                    )
                raise IntegrityError(f"{path}: not an lctrain checkpoint (first bytes {head[:8]!r})")
            if len(head) < len(MAGIC) + 8:
                raise _Bad("the header length is cut short")
            (n,) = struct.unpack("<Q", head[len(MAGIC):])
            if n > min(MAX_HEADER_BYTES, size - len(head)):
                raise _Bad(f"header of {n} bytes in a file of {size}")
            try:
                header = json.loads(f.read(n))
            except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
                raise _Bad(f"header is not JSON ({type(exc).__name__})") from None
            if not isinstance(header, dict):
                raise _Bad("header is not a JSON object")
            if header.get("format") != FORMAT:
                raise _Bad(f"format {str(header.get('format'))[:40]!r}")
            if header.get("format_version") != VERSION:
                raise IntegrityError(
                    f"{path}: checkpoint format version {str(header.get('format_version'))[:20]}, this lctrain reads {VERSION}"
                )
            start = -(-(len(head) + n) // ALIGN) * ALIGN
            state = _Decoder(f, header.get("arrays"), start, size).value(header.get("tree"))
    except _Bad as exc:
        raise IntegrityError(f"{path}: not a valid lctrain checkpoint: {exc}") from None
    except OSError as exc:
        raise IntegrityError(f"{path}: cannot read the checkpoint ({exc.strerror or exc})") from None
    try:
        check_state(state)
    except _Bad as exc:
        raise IntegrityError(f"{path}: not a valid lctrain checkpoint: {exc}") from None
    return state


def _need(state: dict, key: str, types: type | tuple[type, ...]) -> Any:
    v = state.get(key)
    if not isinstance(v, types) or isinstance(v, bool):
        raise _Bad(f"{key!r} is a {type(v).__name__}, expected {types}")
    return v


def check_model_size(build: Any, model_config: Any, state: dict) -> None:
    """Refuse, before allocating a model, a checkpoint whose recorded config describes a model with
    more weights than the checkpoint holds (a few KB of crafted config asking for a huge network):
    the parts are built on the meta device first, which allocates nothing."""
    try:
        with torch.device("meta"):
            parts = build(model_config)
    except (ValueError, TypeError, RuntimeError, ConfigError) as exc:
        raise IntegrityError(f"checkpoint records a model lctrain cannot build: {exc}") from None
    need = sum(t.numel() * t.element_size() for m in parts.values() for t in m.state_dict().values())
    have = sum(t.numel() * t.element_size() for sd in state["parts"].values() for t in sd.values())
    if need > have:
        raise IntegrityError(
            f"checkpoint's config describes a model of {need} bytes of weights but it holds {have}: not its model"
        )


def restore_into(target: Any, state_dict: Any, what: str) -> None:
    """``target.load_state_dict(state_dict)`` (a module, optimiser or scaler), a mismatch (a
    checkpoint of another architecture, a crafted file) being one IntegrityError line."""
    if not isinstance(state_dict, dict):
        raise IntegrityError(f"checkpoint has no state for {what}")
    try:
        target.load_state_dict(state_dict)
    except (RuntimeError, KeyError, ValueError, TypeError, IndexError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise IntegrityError(f"checkpoint does not fit {what}: {first[:300]}") from None


_SCALARS = {"int": (int,), "float": (int, float), "bool": (bool,), "str": (str,), "str | None": (str, type(None)),
            "float | None": (int, float, type(None))}


def check_config(config: dict) -> None:
    """Every recorded FitConfig field has its field's type (unknown fields are dropped by
    FitConfig.from_dict), so a crafted config fails here and not as a TypeError in __post_init__."""
    from dataclasses import fields

    from .config import FitConfig

    for f in fields(FitConfig):
        if f.name not in config:
            continue
        v = config[f.name]
        if f.type == "tuple[int, ...]":
            ok = isinstance(v, list | tuple) and all(isinstance(x, int) and not isinstance(x, bool) for x in v)
        else:
            types = _SCALARS.get(str(f.type), (object,))
            ok = isinstance(v, types) and (bool in types or not isinstance(v, bool))
        if not ok:
            raise _Bad(f"config field {f.name!r} is {str(v)[:40]!r}, expected {f.type}")


def check_state(state: Any) -> None:
    """The fields train.py and evaluate.py read, with their types, so that a well-formed file with
    the wrong content fails here in one line and not deep inside a resume."""
    if not isinstance(state, dict) or state.get("format") != FORMAT or state.get("format_version") != VERSION:
        raise _Bad("its state is not an lctrain state")
    _need(state, "epoch", int)
    check_config(_need(state, "config", dict))
    if not isinstance(state.get("input_size", 112), int) or not 1 <= state.get("input_size", 112) <= 4096:
        raise _Bad(f"'input_size' {state.get('input_size')!r} is not a frame size")
    classes = _need(state, "classes", list)
    if not classes or not all(isinstance(c, str) for c in classes):
        raise _Bad("'classes' is not a list of names")
    for group in ("parts", "optimizers", "scalers"):
        for name, sub in _need(state, group, dict).items():
            if not isinstance(sub, dict):
                raise _Bad(f"{group}[{name!r}] is a {type(sub).__name__}, expected a state dict")
    for name, sd in state["parts"].items():
        bad = [k for k, t in sd.items() if not isinstance(t, torch.Tensor)]
        if bad:
            raise _Bad(f"parts[{name!r}][{bad[0]!r}] is not a tensor")
    _need(state, "history", list)
    _need(state, "best_macro_f1", (int, float))
    rng = _need(state, "rng", dict)
    t, n, p = rng.get("torch"), rng.get("numpy"), rng.get("python")
    if not (isinstance(t, torch.Tensor) and t.dtype == torch.uint8 and t.dim() == 1):
        raise _Bad("rng['torch'] is not a byte tensor")
    if not (isinstance(n, tuple) and len(n) == 5 and n[0] == "MT19937" and isinstance(n[1], np.ndarray)
            and n[1].shape == (624,) and n[1].dtype == np.uint32):
        raise _Bad("rng['numpy'] is not a numpy MT19937 state")
    if not (isinstance(p, tuple) and len(p) == 3 and isinstance(p[1], tuple) and len(p[1]) == 625
            and all(isinstance(x, int) for x in p[1])):
        raise _Bad("rng['python'] is not a random.getstate() state")
