"""Load the JSON Schemas shipped in ``lcprep/schemas`` (a link to the top-level ``schemas/``)."""

from __future__ import annotations

import json
from functools import cache
from importlib import resources
from typing import Any

MANIFEST_SCHEMA = "manifest.schema.json"
SAMPLE_SCHEMA = "sample.schema.json"


@cache
def load_schema(name: str) -> dict[str, Any]:
    """A schema by file name, from the installed package (works from a wheel and a checkout)."""
    return json.loads(resources.files("lcprep").joinpath("schemas", name).read_text("utf-8"))


@cache
def validator(name: str):
    """A draft 2020-12 validator for one schema (checked once, then cached)."""
    from jsonschema import Draft202012Validator

    schema = load_schema(name)
    Draft202012Validator.check_schema(schema)
    return Draft202012Validator(schema)


MAX_DEPTH = 64  # our documents nest 4 deep; the validator recurses (~5 frames a level)


def nesting_depth(instance: Any, stop: int = MAX_DEPTH) -> int:
    """How deep lists and objects nest (counted without recursion, up to ``stop + 1``)."""
    depth, level = 0, [instance]
    while level and depth <= stop:
        nxt = []
        for v in level:
            if isinstance(v, dict):
                nxt.extend(v.values())
            elif isinstance(v, list):
                nxt.extend(v)
        if nxt:
            depth += 1
        level = nxt
    return depth


def schema_errors(instance: Any, name: str) -> list[str]:
    """Every violation as ``path: message`` (empty when valid), in a stable order. A document
    nested deeper than MAX_DEPTH is one violation, found before the validator recurses into it
    (a few hundred levels would raise RecursionError there)."""
    if nesting_depth(instance) > MAX_DEPTH:
        return [f"(top): nests deeper than {MAX_DEPTH} levels"]
    errors = sorted(validator(name).iter_errors(instance), key=lambda e: list(map(str, e.absolute_path)))
    out = []
    for e in errors:
        path = "/".join(str(p) for p in e.absolute_path) or "(top)"
        out.append(f"{path}: {e.message if len(e.message) <= 200 else e.message[:197] + '...'}")
    return out


def require_valid(instance: Any, name: str, where: str, what: str) -> Any:
    """``instance`` when it follows schema ``name``; else one FormatError line naming the file, the
    first violation and how many more. Readers call this before using any field, so an ill-typed
    field is this line and never an AttributeError or TypeError later."""
    from lcprep.errors import FormatError

    errors = schema_errors(instance, name)
    if errors:
        more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
        raise FormatError(where, None, errors[0] + more, f"{what} following schemas/{name}")
    return instance
