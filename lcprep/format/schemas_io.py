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


def schema_errors(instance: Any, name: str) -> list[str]:
    """Every violation as ``path: message`` (empty when valid), in a stable order."""
    errors = sorted(validator(name).iter_errors(instance), key=lambda e: list(map(str, e.absolute_path)))
    out = []
    for e in errors:
        path = "/".join(str(p) for p in e.absolute_path) or "(top)"
        out.append(f"{path}: {e.message if len(e.message) <= 200 else e.message[:197] + '...'}")
    return out
