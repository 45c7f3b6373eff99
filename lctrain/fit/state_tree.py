"""A checkpoint's training state as a tagged JSON tree, read back.

Both checkpoint readers (the safetensors one and the read-only version 2) store the state the same
way: JSON, with ``{"$tuple": [...]}``, ``{"$dict": [[k, v], ...]}`` (non-string keys),
``{"$float": "nan"}`` and references to the file's arrays (``$tensor``, ``$ndarray``). The walk,
its depth bound and the plain tags live here once; each reader says how its arrays are found.
Nothing in the tree can name code: an unknown tag is refused.
"""

from __future__ import annotations

from typing import Any

MAX_DEPTH = 64  # the state nests 6 deep; a deeper tree is not ours


class Bad(Exception):
    """A file that is not one lctrain wrote; the caller makes it one IntegrityError line."""


class TreeDecoder:
    """The walk over a state tree; subclasses give :meth:`tensor` and :meth:`ndarray`."""

    def tensor(self, body: Any) -> Any:
        raise NotImplementedError

    def ndarray(self, body: Any) -> Any:
        raise NotImplementedError

    def value(self, v: Any, depth: int = 0) -> Any:
        if depth > MAX_DEPTH:
            raise Bad(f"the state nests deeper than {MAX_DEPTH}")
        if v is None or isinstance(v, bool | int | float | str):
            return v
        if isinstance(v, list):
            return [self.value(x, depth + 1) for x in v]
        if not isinstance(v, dict):
            raise Bad(f"unexpected JSON value {type(v).__name__}")
        tags = [k for k in v if k.startswith("$")]
        if not tags:
            return {k: self.value(x, depth + 1) for k, x in v.items()}
        if len(v) != 1:
            raise Bad(f"tagged object with keys {sorted(v)[:5]}")
        tag, body = tags[0], v[tags[0]]
        if tag == "$tensor":
            return self.tensor(body)
        if tag == "$ndarray":
            return self.ndarray(body)
        if tag == "$tuple" and isinstance(body, list):
            return tuple(self.value(x, depth + 1) for x in body)
        if tag == "$dict" and isinstance(body, list):
            out: dict[Any, Any] = {}
            for pair in body:
                if not isinstance(pair, list) or len(pair) != 2:
                    raise Bad("a $dict entry is not a [key, value] pair")
                key = self.value(pair[0], depth + 1)
                if not isinstance(key, int | str) or isinstance(key, bool):
                    raise Bad(f"a $dict key is a {type(key).__name__}")
                out[key] = self.value(pair[1], depth + 1)
            return out
        if tag == "$float" and body in ("nan", "inf", "-inf"):
            return float(body)
        raise Bad(f"unknown tag {tag!r}")
