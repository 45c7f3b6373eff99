"""lcprep's and lctrain's one JSON writer and reader: canonical bytes (sorted keys, an indent, a
trailing newline; same object, same bytes), written atomically; JSON read back from bytes or a
location, a malformed file one FormatError naming file, line and text."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from lcprep.errors import FormatError
from lcprep.io.atomic import atomic_write_bytes
from lcprep.io.urls import MAX_JSON_BYTES, read_bytes


def plain(obj: Any) -> Any:
    """``obj`` as JSON would read it back (tuples become lists), so dicts validate like files do."""
    return json.loads(json.dumps(obj, allow_nan=False))


def json_bytes(obj: Any, *, indent: int = 2, ensure_ascii: bool = False, allow_nan: bool = False) -> bytes:
    """Canonical JSON: sorted keys, ``indent``, trailing newline (same object, same bytes).

    lcprep's files (manifest.json, build.json, the build's state) keep the defaults: UTF-8 text,
    NaN refused (it is not JSON). lctrain's report.json files and predict.json have always been
    written with ``json``'s own defaults (``\\uXXXX`` escapes, NaN written as ``NaN``) and say so
    (``ensure_ascii=True, allow_nan=True``), so that their bytes stay what they were.
    """
    text = json.dumps(obj, sort_keys=True, indent=indent, ensure_ascii=ensure_ascii, allow_nan=allow_nan)
    return (text + "\n").encode()


def atomic_write_json(
    path: str | Path, obj: Any, *, indent: int = 2, ensure_ascii: bool = False, allow_nan: bool = False
) -> Path:
    """:func:`json_bytes` written atomically (the folder made if needed); an object that is not
    JSON leaves the old file as it was."""
    data = json_bytes(obj, indent=indent, ensure_ascii=ensure_ascii, allow_nan=allow_nan)
    return atomic_write_bytes(path, data)


def parse_json(data: bytes, where: str) -> Any:
    """JSON from bytes; a malformed file is a FormatError naming file, line and text."""
    try:
        return json.loads(data.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise FormatError(where, None, repr(data[:40]), "UTF-8 JSON") from exc
    except RecursionError:
        raise FormatError(where, None, repr(data[:40]), "JSON nested less than a thousand levels deep") from None
    except json.JSONDecodeError as exc:
        line = data.decode("utf-8").splitlines()[exc.lineno - 1] if exc.lineno else ""
        raise FormatError(where, exc.lineno, line, f"JSON ({exc.msg})") from exc


def read_json(location: str | Path) -> Any:
    """The JSON file at a path or URL (at most ``MAX_JSON_BYTES``), parsed by :func:`parse_json`."""
    return parse_json(read_bytes(str(location), MAX_JSON_BYTES), str(location))
