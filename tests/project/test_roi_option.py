"""One --roi syntax across both command lines (issue 23): x1..x4 everywhere, a bare number
refused the same way in every command, a bad scale one line and exit 2."""

from __future__ import annotations

import click
import pytest

from lcprep.cli import cli as lcprep_cli
from lcprep.cli import main as lcprep_main
from lcprep.clikit import RoiOption, parse_roi
from lcprep.errors import ConfigError
from lctrain.cli import cli as lctrain_cli
from lctrain.cli import main as lctrain_main

# every command with a --roi option, with the arguments it needs to reach the option check
ROI_COMMANDS = [
    (lcprep_main, ["build", "src", "--out", "o"]),
    (lcprep_main, ["export-mcap", "d", "--out", "o.mcap"]),
    (lcprep_main, ["preview", "d", "--out", "o.png"]),
    (lctrain_main, ["fit", "ds", "--out", "o"]),
    (lctrain_main, ["eval", "c.pt", "ds"]),
    (lctrain_main, ["predict", "c.pt", "d", "--out", "o"]),
]


def test_every_roi_option_is_the_one_type():
    found = []
    for group in (lcprep_cli, lctrain_cli):
        ctx = click.Context(group)
        for name in group.list_commands(ctx):
            for p in group.get_command(ctx, name).params:
                if "--roi" in getattr(p, "opts", ()):
                    assert isinstance(p.type, RoiOption), f"{group.name} {name} --roi is {p.type!r}"
                    found.append(name)
    assert sorted(found) == sorted(argv[0] for _, argv in ROI_COMMANDS)


@pytest.mark.parametrize("main, argv", ROI_COMMANDS, ids=lambda v: v[0] if isinstance(v, list) else "")
@pytest.mark.parametrize("value, expect", [
    ("3", "write the scale as x3"),
    ("x5", "among x1, x2, x3, x4"),
    ("x0", "among x1, x2, x3, x4"),
    ("big", "among x1, x2, x3, x4"),
])
def test_a_bad_roi_is_the_same_one_line_everywhere(main, argv, value, expect, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        main([*argv, "--roi", value])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and expect in err and len(err.strip().splitlines()) == 1, err
    assert list(tmp_path.iterdir()) == []


def test_parse_roi():
    assert parse_roi("x3") == (3,) and parse_roi("X1, x2,x3,x4") == (1, 2, 3, 4)
    for bad in ("3", "x1,2", "", "x", "x3.0", "x-1"):
        with pytest.raises(ConfigError):
            parse_roi(bad)
