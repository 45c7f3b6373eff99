"""Checkpoints: everything needed to continue training exactly, in one safetensors file.

A checkpoint holds the model parts, their optimisers (and AMP scalers), the epoch just finished,
the whole fit config, the dataset manifest's sha256, the metric history, the best score so far and
the RNG states, so ``--resume`` after epoch k computes the same weights as an uninterrupted run.

The file is a safetensors file (no pickle, read by Hugging Face, timm and most tooling). Every tensor
of the state is a safetensors tensor named by its place in the state (``parts.spatial.conv1.weight``,
``optimizers.spatial.state.0.exp_avg``, ``rng.torch``); the rest is one JSON document, the value of
the metadata key ``lctrain`` (one key: safetensors writes its metadata in hash order, so several
keys would make the same state give different bytes)::

    format             "lctrain-checkpoint"
    format_version     3
    tensor_data_sha256 sha256 of every byte after the header (the tensor data)
    state              the state, each tensor replaced by {"$tensor": name} and each numpy array by
                       {"$ndarray": [name, dtype]}; tuples, dicts with non-string keys (optimiser
                       state is keyed by parameter index) and non-finite floats are tagged
                       objects, so a loaded state equals the saved one value for value

so the weights of a run open with safetensors alone (docs/training.md, "Checkpoints")::

    with safe_open("runs/demo/best.pt", "pt") as f:
        spatial = {k.removeprefix("parts.spatial."): f.get_tensor(k)
                   for k in f.keys() if k.startswith("parts.spatial.")}

Checkpoints are shared between machines, so a checkpoint file is untrusted input. safetensors checks
every offset and shape against the file before it allocates; lctrain adds the digest, checked before
any tensor is read, so a damaged file is refused in one line instead of serving other weights, and
bytes after the tensor data are refused. Files of the container lctrain wrote before (version 2,
:mod:`lctrain.fit.checkpoint_v2`) still load; a pickle (``torch.save``) is refused without being unpickled.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import random
import shutil
import struct
from pathlib import Path
from typing import Any

import numpy as np
import safetensors.torch
import torch
from safetensors import SafetensorError, safe_open

from lcprep.errors import ConfigError, IntegrityError, shown
from lcprep.io import atomic_path, atomic_write

from . import checkpoint_v2
from .state_tree import Bad, TreeDecoder

FORMAT = "lctrain-checkpoint"
VERSION = 3  # 1 was torch.save (pickle; refused), 2 lctrain's own container (still read)
META_KEY = "lctrain"
DIGEST_KEY = "tensor_data_sha256"
MAX_HEADER_BYTES = 64 * 1024 * 1024  # a full-size run's header is ~200 KB
_CHUNK = 1 << 20

# Plain numeric dtypes only: nothing that could need an object constructor to rebuild.
_TORCH_DTYPES = frozenset(
    (torch.float64, torch.float32, torch.float16, torch.bfloat16, torch.int64, torch.int32, torch.int16,
     torch.int8, torch.uint8, torch.uint16, torch.uint32, torch.uint64, torch.bool)
)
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
        self.tensors: dict[str, torch.Tensor] = {}
        self._storages: set[int] = set()

    def _add(self, t: torch.Tensor, where: str) -> str:
        name, n = where, 1
        while name in self.tensors:  # a dict key holding a dot can meet another path
            n += 1
            name = f"{where}~{n}"
        t = t.detach().cpu().contiguous()
        # safetensors refuses tensors that share memory (views, tied weights): each gets its own bytes
        storage = t.untyped_storage()
        if storage.data_ptr() in self._storages or storage.nbytes() != t.numel() * t.element_size():
            t = t.clone()
        if t.numel():
            self._storages.add(t.untyped_storage().data_ptr())
        self.tensors[name] = t
        return name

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
            if v.dtype not in _TORCH_DTYPES:
                raise TypeError(f"{where}: tensor dtype {v.dtype} is not storable in a checkpoint")
            return {"$tensor": self._add(v, where)}
        if isinstance(v, np.ndarray):
            a = np.ascontiguousarray(v)
            if a.dtype.str not in _NUMPY_DTYPES:
                raise TypeError(f"{where}: array dtype {a.dtype} is not storable in a checkpoint")
            return {"$ndarray": [self._add(torch.from_numpy(a.copy()), where), a.dtype.str]}
        if isinstance(v, tuple):
            return {"$tuple": [self.value(x, f"{where}.{i}") for i, x in enumerate(v)]}
        if isinstance(v, list):
            return [self.value(x, f"{where}.{i}") for i, x in enumerate(v)]
        if isinstance(v, dict):
            if all(isinstance(k, str) and not k.startswith("$") for k in v):
                return {k: self.value(x, f"{where}.{k}") for k, x in v.items()}
            return {"$dict": [[self.value(k, where), self.value(x, f"{where}.{k}")] for k, x in v.items()]}
        raise TypeError(f"{where}: a {type(v).__name__} is not storable in a checkpoint")


def _data_start(blob: bytes | memoryview) -> int:
    return 8 + struct.unpack("<Q", blob[:8])[0]


def encode(state: dict[str, Any]) -> bytes:
    """The checkpoint file's bytes."""
    enc = _Encoder()
    tree = {k: enc.value(v, k) for k, v in {"format": FORMAT, "format_version": VERSION, **state}.items()}
    def meta(digest: str) -> dict[str, str]:
        # Insertion order, not sorted keys: a state_dict comes back in the order it was saved.
        doc = {"format": FORMAT, "format_version": VERSION, DIGEST_KEY: digest, "state": tree}
        return {META_KEY: json.dumps(doc, separators=(",", ":"), allow_nan=False)}

    # The data layout depends on the tensors only, so the digest of a first serialisation is the
    # digest of the final one, whose metadata only adds it.
    draft = safetensors.torch.save(enc.tensors, meta(""))
    digest = hashlib.sha256(memoryview(draft)[_data_start(draft):]).hexdigest()
    del draft
    return safetensors.torch.save(enc.tensors, meta(digest))


def save(path: str | Path, state: dict[str, Any]) -> None:
    """Write the state to a temp name beside the target, then rename: readers never see half a file."""
    blob = encode(state)
    atomic_write(path, lambda f: f.write(blob))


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
class _Decoder(TreeDecoder):
    def __init__(self, get: Any, names: list[str]):
        self.get, self.names, self.used = get, set(names), set()

    def tensor(self, name: Any) -> torch.Tensor:
        if not isinstance(name, str) or name not in self.names:
            raise Bad(f"the state names a tensor {str(name)[:60]!r} the file does not hold")
        if name in self.used:
            raise Bad(f"tensor {name[:60]!r} is referenced twice")
        self.used.add(name)
        t = self.get(name)
        if t.dtype not in _TORCH_DTYPES:
            raise Bad(f"tensor {name[:60]!r} has dtype {t.dtype}, not one lctrain writes")
        return t

    def ndarray(self, body: Any) -> np.ndarray:
        if not (isinstance(body, list) and len(body) == 2):
            raise Bad("a $ndarray is not a [tensor name, dtype] pair")
        if body[1] not in _NUMPY_DTYPES:
            raise Bad(f"array dtype {str(body[1])[:20]!r} is not one lctrain writes")
        a = self.tensor(body[0]).numpy()
        if a.dtype.str != body[1]:
            raise Bad(f"tensor {body[0][:60]!r} holds {a.dtype.str}, its state says {body[1]}")
        return a


def _tensor_data_sha256(f: Any, start: int) -> str:
    h = hashlib.sha256()
    f.seek(start)
    while chunk := f.read(_CHUNK):
        h.update(chunk)
    return h.hexdigest()


def _read(path: Path, f: Any, size: int) -> dict[str, Any]:
    """The state of a safetensors checkpoint: header bounds, then the digest, then the tensors."""
    (n,) = struct.unpack("<Q", f.read(8))
    if n > min(MAX_HEADER_BYTES, size - 8):
        raise Bad(f"header of {n} bytes in a file of {size}")
    digest = _tensor_data_sha256(f, 8 + n)
    try:
        with safe_open(str(path), "pt") as st:  # validates every offset and shape against the file
            text = (st.metadata() or {}).get(META_KEY)
            if text is None:
                raise Bad(f"a safetensors file, but not an lctrain checkpoint (no {META_KEY!r} metadata)")
            try:
                doc = json.loads(text)
            except (json.JSONDecodeError, RecursionError) as exc:
                raise Bad(f"its {META_KEY!r} metadata is not JSON ({type(exc).__name__})") from None
            if not isinstance(doc, dict) or doc.get("format") != FORMAT:
                raise Bad(f"a safetensors file, but not an lctrain checkpoint "
                          f"({META_KEY!r} metadata of another format)")
            if doc.get("format_version") != VERSION:
                raise _Unsupported(f"checkpoint format version {str(doc.get('format_version'))[:20]}")
            if doc.get(DIGEST_KEY) != digest:
                raise IntegrityError(
                    f"{path}: damaged checkpoint: its tensor data does not match the sha256 recorded in it "
                    f"(flipped or lost bytes); use an intact copy"
                )
            tree = doc.get("state")
            if not isinstance(tree, dict):
                raise Bad("its state is not a JSON object")
            names = list(st.keys())
            dec = _Decoder(st.get_tensor, names)
            state = {k: dec.value(v) for k, v in tree.items()}
            if dec.used != set(names):
                raise Bad(f"it holds {len(set(names) - dec.used)} tensor(s) its state does not name")
    except SafetensorError as exc:
        text = str(exc)
        if "not fully covered" in text:
            raise Bad("bytes after (or missing from) its tensor data: "
                      "the file does not end where its header says") from None
        raise Bad(f"safetensors: {text[:200]}") from None
    return state


class _Unsupported(Exception):
    """A format version this lctrain does not read."""


def load(path: str | Path) -> dict[str, Any]:
    """The state saved by :func:`save` (or by lctrain's earlier container). Anything else, damage
    included, is one IntegrityError line; a pickle-based file is refused without being unpickled."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such checkpoint")
    try:
        with open(path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            head = f.read(9)
            f.seek(0)
            if head.startswith(checkpoint_v2.MAGIC):
                state = checkpoint_v2.read(f, size, FORMAT, _Unsupported)
                state["format_version"] = VERSION  # same state, older container
            elif head[8:9] == b"{":  # safetensors: an 8-byte header length, then the JSON header
                state = _read(path, f, size)
            elif head.startswith(_PICKLE_SIGNS):
                raise IntegrityError(
                    f"{path}: a pickle-based checkpoint (torch.save); lctrain refuses to unpickle "
                    f"checkpoints because unpickling can run code: train it again with this lctrain"
                )
            else:
                raise IntegrityError(f"{path}: not an lctrain checkpoint (first bytes {head[:8]!r})")
    except Bad as exc:
        raise IntegrityError(f"{path}: not a valid lctrain checkpoint: {exc}") from None
    except _Unsupported as exc:
        raise IntegrityError(f"{path}: {exc}, this lctrain reads {checkpoint_v2.VERSION} and {VERSION}") from None
    except OSError as exc:
        raise IntegrityError(f"{path}: cannot read the checkpoint ({exc.strerror or exc})") from None
    try:
        check_state(state)
    except Bad as exc:
        raise IntegrityError(f"{path}: not a valid lctrain checkpoint: {exc}") from None
    return state


def _need(state: dict, key: str, types: type | tuple[type, ...]) -> Any:
    v = state.get(key)
    if not isinstance(v, types) or isinstance(v, bool):
        raise Bad(f"{key!r} is a {type(v).__name__}, expected {types}")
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


def _refuse_other_shapes(module: torch.nn.Module, state_dict: dict, what: str) -> None:
    """Name what differs between a module and a checkpoint's state for it (torch's own message
    starts with a line that names nothing): the first parameter whose shape differs, expected vs
    found, or the names missing and unexpected (a few of each)."""
    want = module.state_dict()
    differ = [k for k in want if k in state_dict and isinstance(state_dict[k], torch.Tensor)
              and tuple(state_dict[k].shape) != tuple(want[k].shape)]
    missing = [k for k in want if k not in state_dict]
    extra = [k for k in state_dict if k not in want]
    if differ:
        k = differ[0]
        more = f" (and {len(differ) - 1} more parameter(s) of other shapes)" if len(differ) > 1 else ""
        raise IntegrityError(f"checkpoint does not fit {what}: parameter {k!r} is expected as {list(want[k].shape)}, "
                             f"the checkpoint holds {list(state_dict[k].shape)}{more}")
    if missing or extra:
        raise IntegrityError(f"checkpoint does not fit {what}: {len(missing)} parameter(s) missing "
                             f"{shown(missing, 4)}, {len(extra)} unexpected {shown(extra, 4)}")


def restore_into(target: Any, state_dict: Any, what: str) -> None:
    """``target.load_state_dict(state_dict)`` (a module, optimiser or scaler), a mismatch (a
    checkpoint of another architecture, a crafted file) being one IntegrityError line."""
    if not isinstance(state_dict, dict):
        raise IntegrityError(f"checkpoint has no state for {what}")
    if isinstance(target, torch.nn.Module):
        _refuse_other_shapes(target, state_dict, what)
    try:
        target.load_state_dict(state_dict)
    except (RuntimeError, KeyError, ValueError, TypeError, IndexError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise IntegrityError(f"checkpoint does not fit {what}: {first[:300]}") from None


_SCALARS = {"int": (int,), "float": (int, float), "bool": (bool,), "str": (str,), "str | None": (str, type(None)),
            "float | None": (int, float, type(None))}


def check_config(config: dict) -> None:
    """Every recorded FitConfig and FitOptions field has its field's type (unknown fields are
    dropped by their from_dict), so a crafted config fails here and not as a TypeError in
    __post_init__."""
    from dataclasses import fields

    from .config import FitConfig
    from .options import FitOptions

    for f in (*fields(FitConfig), *fields(FitOptions)):
        if f.name not in config:
            continue
        v = config[f.name]
        if f.type == "tuple[int, ...]":
            ok = isinstance(v, list | tuple) and all(isinstance(x, int) and not isinstance(x, bool) for x in v)
        elif f.type == "tuple[str, ...]":  # init_from: one path as a string, several as a list, none
            ok = v is None or isinstance(v, str) or (isinstance(v, list | tuple) and all(isinstance(x, str) for x in v))
        else:
            types = _SCALARS.get(str(f.type), (object,))
            ok = isinstance(v, types) and (bool in types or not isinstance(v, bool))
        if not ok:
            raise Bad(f"config field {f.name!r} is {str(v)[:40]!r}, expected {f.type}")


def check_state(state: Any) -> None:
    """The fields train.py and evaluate.py read, with their types, so that a well-formed file with
    the wrong content fails here in one line and not deep inside a resume."""
    if not isinstance(state, dict) or state.get("format") != FORMAT or state.get("format_version") != VERSION:
        raise Bad("its state is not an lctrain state")
    _need(state, "epoch", int)
    check_config(_need(state, "config", dict))
    if not isinstance(state.get("input_size", 112), int) or not 1 <= state.get("input_size", 112) <= 4096:
        raise Bad(f"'input_size' {state.get('input_size')!r} is not a frame size")
    classes = _need(state, "classes", list)
    if not classes or not all(isinstance(c, str) for c in classes):
        raise Bad("'classes' is not a list of names")
    for group in ("parts", "optimizers", "scalers"):
        for name, sub in _need(state, group, dict).items():
            if not isinstance(sub, dict):
                raise Bad(f"{group}[{name!r}] is a {type(sub).__name__}, expected a state dict")
    for name, sd in state["parts"].items():
        bad = [k for k, t in sd.items() if not isinstance(t, torch.Tensor)]
        if bad:
            raise Bad(f"parts[{name!r}][{bad[0]!r}] is not a tensor")
    _need(state, "history", list)
    _need(state, "best_macro_f1", (int, float))
    rng = _need(state, "rng", dict)
    t, n, p = rng.get("torch"), rng.get("numpy"), rng.get("python")
    if not (isinstance(t, torch.Tensor) and t.dtype == torch.uint8 and t.dim() == 1):
        raise Bad("rng['torch'] is not a byte tensor")
    if not (isinstance(n, tuple) and len(n) == 5 and n[0] == "MT19937" and isinstance(n[1], np.ndarray)
            and n[1].shape == (624,) and n[1].dtype == np.uint32):
        raise Bad("rng['numpy'] is not a numpy MT19937 state")
    if not (isinstance(p, tuple) and len(p) == 3 and isinstance(p[1], tuple) and len(p[1]) == 625
            and all(isinstance(x, int) for x in p[1])):
        raise Bad("rng['python'] is not a random.getstate() state")
