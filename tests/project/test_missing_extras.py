"""Every "missing module" message names the extra that brings it (issue 23), in one line."""

from __future__ import annotations

import subprocess
import sys

import pytest

CASES = {
    "aiohttp for an http:// dataset": (
        "aiohttp", "from lcprep.cli import main; main(['pull', 'http://127.0.0.1:9/x', 'out'])", "[http]"),
    "s3fs for an s3:// dataset": (
        "s3fs", "from lcprep.cli import main; main(['verify', 's3://bucket/x'])", "[s3]"),
    "ray for --engine ray": (
        "ray", "from lcprep.engine.ray import RayEngine; RayEngine()", "[ray]"),
    "onnxscript for lctrain export": (
        "onnxscript", "from lctrain.fit.export import _require; _require('lctrain export --onnx')", "[onnx]"),
}


@pytest.mark.parametrize("name", list(CASES))
def test_a_missing_module_names_its_extra(name, tmp_path):
    module, code, extra = CASES[name]
    hide = f"import sys; sys.modules[{module!r}] = None\n"
    wrapped = hide + "from lcprep.errors import LcprepError\ntry:\n    " + code.replace("; ", "\n    ") + (
        "\nexcept LcprepError as exc:\n    print(exc)\n    raise SystemExit(2)\n")
    r = subprocess.run([sys.executable, "-c", wrapped], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    out = (r.stdout + r.stderr).strip()
    assert r.returncode == 2, out
    line = out.splitlines()[-1]
    assert module in line and extra in line and "pip install" in line and "Traceback" not in out, out
