"""`lctrain --help` and every subcommand's --help import no torch; without torch, a command is one
line naming torch and the [train] extra, exit 2 (issue 23)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from lctrain.cli import COMMANDS

HELP = """
import sys
from lctrain.cli import main
try:
    main({argv!r})
except SystemExit as exc:
    assert exc.code in (0, None), exc.code
loaded = sorted(m for m in sys.modules if m == "torch" or m.startswith("torch."))
print("TORCH-MODULES", loaded)
"""


def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("argv", [["--help"], ["--version"], *([c, "--help"] for c in COMMANDS)])
def test_help_imports_no_torch(argv):
    res = _run(HELP.format(argv=argv))
    assert res.returncode == 0, res.stderr
    assert "TORCH-MODULES []" in res.stdout, res.stdout[-400:]
    assert "Usage:" in res.stdout or "version" in res.stdout


HIDDEN = """
import sys
sys.modules["torch"] = None  # any import of torch now raises ModuleNotFoundError, as where it is absent
from lctrain.cli import main
main({argv!r})
"""


def test_every_help_works_with_torch_absent():
    for argv in (["--help"], *([c, "--help"] for c in COMMANDS)):
        res = _run(HIDDEN.format(argv=argv))
        assert res.returncode == 0 and "Usage:" in res.stdout, (argv, res.stderr)


@pytest.mark.parametrize("argv", [
    ["fit", "somewhere", "--out", "runs/x"],
    ["eval", "best.pt", "somewhere"],
    ["export", "best.pt", "--onnx", "m.onnx"],
    ["predict", "best.pt", "drives", "--out", "pred"],
])
def test_a_command_without_torch_is_one_line_naming_the_extra(argv, tmp_path):
    res = subprocess.run([sys.executable, "-c", HIDDEN.format(argv=argv)], capture_output=True, text=True,
                         timeout=120, cwd=tmp_path)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "torch" in lines[0] and "[train]" in lines[0], res.stderr
    assert "Traceback" not in res.stderr
