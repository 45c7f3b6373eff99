"""lcprep must work where torch is absent: the reader and the CLI never import it."""

from __future__ import annotations

import subprocess
import sys

from tests.lcprep.test_prevention_util import make_drive


def test_reader_and_cli_work_without_torch(tmp_path):
    d = make_drive(tmp_path)
    code = f"""
import sys
sys.modules["torch"] = None  # any import of torch now raises ImportError
import lcprep.prevention as p, lcprep.cli
from lcprep.cli.info import command
drive = p.open_drive({str(d)!r})
assert len(list(p.iter_frames(drive, 0, 3))) == 3
from lcprep.cli import main
main(["info", {str(d)!r}, "--json"])
assert "torch" not in [m for m in sys.modules if sys.modules[m] is not None]
"""
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    assert '"name": "r1d1"' in res.stdout
