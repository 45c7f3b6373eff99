"""Every option of the lcprep and lctrain commands: help text, numbers range-checked by click,
and a bad value is one `PROG: error:` line with exit 2 (no traceback, nothing run)."""

from __future__ import annotations

import click
import pytest

from lcprep.cli import cli as lcprep_cli
from lcprep.cli import main as lcprep_main
from lctrain.cli import cli as lctrain_cli
from lctrain.cli import main as lctrain_main


def _commands(group: click.Group):
    ctx = click.Context(group)
    for name in group.list_commands(ctx):
        yield name, group.get_command(ctx, name)


GROUPS = {"lctrain": lctrain_cli, "lcprep": lcprep_cli}


@pytest.mark.parametrize("prog", list(GROUPS))
def test_every_option_has_help_and_numbers_are_ranges(prog):
    group = GROUPS[prog]
    problems = []
    for name, cmd in [("", group), *_commands(group)]:
        for p in cmd.params:
            if not isinstance(p, click.Option):
                continue
            where = f"{prog} {name} {p.opts[0]}".replace("  ", " ")
            if not p.help and p.name not in ("help", "version"):
                problems.append(f"{where}: no help text")
            if type(p.type) in (click.types.IntParamType, click.types.FloatParamType):
                problems.append(f"{where}: plain {p.type.name}, not a click.IntRange/FloatRange")
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("argv, expect", [
    (["fit", "DS", "--out", "O", "--lr", "-1"], "'--lr': -1.0 is not in the range x>0"),
    (["fit", "DS", "--out", "O", "--dropout", "1.5"], "'--dropout': 1.5 is not in the range 0<=x<1"),
    (["fit", "DS", "--out", "O", "--width", "0"], "'--width': 0.0 is not in the range x>0"),
    (["fit", "DS", "--out", "O", "--workers", "-4"], "'--workers': -4 is not in the range x>=0"),
    (["fit", "DS", "--out", "O", "--epochs", "0"], "'--epochs': 0 is not in the range x>=1"),
    (["eval", "C", "DS", "--workers", "-4"], "'--workers': -4 is not in the range x>=0"),
    (["eval", "C", "DS", "--split", "test"], "'--split': 'test' is not one of"),
    (["fit"], "Missing argument 'DATASET'"),
])
def test_lctrain_bad_values_are_one_line(argv, expect, capsys):
    with pytest.raises(SystemExit) as exc:
        lctrain_main(argv)
    err = capsys.readouterr().err
    assert exc.value.code == 2 and len(err.strip().splitlines()) == 1, err
    assert err.startswith("lctrain: error: ") and expect in err and "--help" in err


@pytest.mark.parametrize("argv, expect", [
    (["build", "SRC", "--out", "O", "--workers", "-4"], "'--workers' / '-j': -4 is not in the range x>=0"),
    (["build", "SRC", "--out", "O", "--max-gap", "-1"], "'--max-gap': -1 is not in the range x>=0"),
    (["build", "SRC", "--out", "O", "--val-fraction", "1.5"], "'--val-fraction': 1.5 is not in the range 0.0<=x<=1.0"),
    (["build", "SRC", "--out", "O", "--jpeg-quality", "0"], "'--jpeg-quality': 0 is not in the range 1<=x<=100"),
    (["preview", "DS", "KEY", "--out", "x.png", "--tile", "4"], "'--tile': 4 is not in the range x>=8"),
    (["export-mcap", "DS", "--out", "x.mcap", "--limit", "0"], "'--limit': 0 is not in the range x>=1"),
])
def test_lcprep_bad_values_are_one_line(argv, expect, capsys):
    with pytest.raises(SystemExit) as exc:
        lcprep_main(argv)
    err = capsys.readouterr().err
    assert exc.value.code == 2 and len(err.strip().splitlines()) == 1, err
    assert err.startswith("lcprep: error: ") and expect in err


def test_library_config_errors_name_the_flag():
    from lcprep.config import BuildConfig
    from lcprep.errors import ConfigError
    with pytest.raises(ConfigError) as exc:
        BuildConfig(max_gap=-1, nlc_stride=0, val_fraction=2.0).validate()  # the one config check
    msg = str(exc.value)
    assert "--max-gap" in msg and "--nlc-stride" in msg and "--val-fraction" in msg
    assert "max_gap" not in msg and "nlc_stride" not in msg


def test_both_clis_share_one_error_style(capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        lcprep_main(["info", str(tmp_path / "missing")])
    own = capsys.readouterr().err
    with pytest.raises(SystemExit):
        lcprep_main(["--log-level", "loud", "info", "x"])
    usage = capsys.readouterr().err
    assert exc.value.code != 0 and own.startswith("lcprep: error: ") and usage.startswith("lcprep: error: ")
    assert len(own.strip().splitlines()) == 1 and len(usage.strip().splitlines()) == 1


def test_log_level_routes_library_diagnostics(capsys):
    import logging

    from lcprep.logs import configure, level_of

    assert level_of(0, None) == logging.INFO and level_of(1, None) == logging.DEBUG
    assert level_of(1, "error") == logging.ERROR  # --log-level wins over -v
    configure("lctrain", logging.WARNING)
    log = logging.getLogger("lctrain.test")
    log.info("hidden")
    log.warning("shown")
    configure("lctrain", logging.DEBUG)
    log.debug("detail")
    err = capsys.readouterr().err
    assert "hidden" not in err and "lctrain: warning: shown" in err and "lctrain: debug: lctrain.test: detail" in err
    configure("lctrain", logging.INFO)


@pytest.mark.parametrize("main", [lcprep_main, lctrain_main])
def test_group_help_lists_every_command_without_cuts(main, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "80")
    main(["--help"])  # returns (exit 0) without SystemExit
    out = capsys.readouterr().out
    commands = out.split("Commands:", 1)[1].strip().splitlines()
    assert commands and all("..." not in line and "…" not in line for line in commands), out
