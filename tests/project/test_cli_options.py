"""Every option of the lcprep and lctrain commands: help text, numbers range-checked by click,
and a bad value is one `PROG: error:` line with exit 2 (no traceback, nothing run)."""

from __future__ import annotations

import click
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lcprep.cli import cli as lcprep_cli
from lcprep.cli import main as lcprep_main
from lcprep.clikit import FloatIn, IntIn, OutPath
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
            if p.count:  # -v -v: click's own counter
                continue
            if isinstance(p.type, click.types.IntParamType | click.types.FloatParamType) and not isinstance(
                p.type, FloatIn | IntIn
            ):
                problems.append(f"{where}: {type(p.type).__name__}, "
                                "not lcprep.clikit's FloatIn/IntIn (finite, bounded)")
            if isinstance(p.type, IntIn) and (p.type.min is None or p.type.max is None):
                problems.append(f"{where}: an integer without an upper bound")
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("argv, expect", [
    (["fit", "DS", "--out", "O", "--lr", "-1"], "'--lr': -1.0 is not in the range x>0"),
    (["fit", "DS", "--out", "O", "--dropout", "1.5"], "'--dropout': 1.5 is not in the range 0<=x<1"),
    (["fit", "DS", "--out", "O", "--width", "0"], "'--width': 0.0 is not in the range 0<x<=16"),
    (["fit", "DS", "--out", "O", "--workers", "-4"], "'--workers': -4 is not in the range 0<=x<=1024"),
    (["fit", "DS", "--out", "O", "--epochs", "0"], "'--epochs': 0 is not in the range 1<=x<=1000000"),
    (["eval", "C", "DS", "--workers", "-4"], "'--workers': -4 is not in the range 0<=x<=1024"),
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
    (["build", "SRC", "--out", "O", "--workers", "-4"], "'--workers' / '-j': -4 is not in the range 0<=x<=1024"),
    (["build", "SRC", "--out", "O", "--max-gap", "-1"], "'--max-gap': -1 is not in the range 0<=x<=10000"),
    (["build", "SRC", "--out", "O", "--val-fraction", "1.5"], "'--val-fraction': 1.5 is not in the range 0.0<=x<=1.0"),
    (["build", "SRC", "--out", "O", "--jpeg-quality", "0"], "'--jpeg-quality': 0 is not in the range 1<=x<=100"),
    (["preview", "DS", "KEY", "--out", "x.png", "--tile", "4"], "'--tile': 4 is not in the range 8<=x<=2048"),
    (["export-mcap", "DS", "--out", "x.mcap", "--limit", "0"], "'--limit': 0 is not in the range 1<=x<=1000000"),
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


def _numeric_options():
    """(prog, command, option) for every number option of both command lines."""
    for prog, group in GROUPS.items():
        for name, cmd in _commands(group):
            for p in cmd.params:
                if isinstance(p, click.Option) and isinstance(p.type, FloatIn | IntIn):
                    yield prog, name, cmd, p


NUMERIC = list(_numeric_options())
MAINS = {"lcprep": lcprep_main, "lctrain": lctrain_main}


def _argv(cmd: click.Command, name: str, first: list[str]) -> list[str]:
    """``name FIRST... ARGS... --REQUIRED X``: the options under test first (click checks parameters
    in command-line order, so they fail before a missing argument could), then placeholders."""
    argv = [name, *first]
    for p in cmd.params:
        if isinstance(p, click.Argument):
            argv.append("ARG")
        elif isinstance(p, click.Option) and p.required and p.opts[0] not in first:
            argv += [p.opts[0], "OUT"]
    return argv


def _in_range(t: FloatIn | IntIn, x: float) -> bool:
    lo_ok = t.min is None or (x > t.min if t.min_open else x >= t.min)
    hi_ok = t.max is None or (x < t.max if t.max_open else x <= t.max)
    return lo_ok and hi_ok


def _ids(rows):
    return [f"{prog}-{name}-{p.name}" for prog, name, _, p in rows]


@pytest.mark.parametrize("prog, name, cmd, p", NUMERIC, ids=_ids(NUMERIC))
@settings(max_examples=25, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(value=st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**22), max_value=10**22),
    st.sampled_from(["nan", "-nan", "inf", "-inf", "Infinity", "1e400", "99999999999999999999", "0", "-1", "1", "0.5"]),
))
def test_a_number_option_accepts_exactly_the_finite_values_in_its_range(prog, name, cmd, p, value):
    import math

    text = str(value)
    try:
        number = int(text) if isinstance(p.type, IntIn) else float(text)
        ok = math.isfinite(number) and _in_range(p.type, number)
    except ValueError:  # "1.5" for an integer option
        ok = False
    try:
        got = p.type.convert(text, p, None)
    except click.BadParameter:
        assert not ok, f"{prog} {name} {p.opts[0]} {text} refused"
    else:
        assert ok, f"{prog} {name} {p.opts[0]} {text} accepted as {got!r}"


@pytest.mark.parametrize("prog, name, cmd, p", NUMERIC, ids=_ids(NUMERIC))
def test_nan_inf_and_past_the_bound_are_one_line_and_exit_2(prog, name, cmd, p, capsys, monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    for edge, is_open in ((p.type.min, p.type.min_open), (p.type.max, p.type.max_open)):
        if edge is not None and not is_open:
            assert p.type.convert(str(edge), p, None) == edge  # a closed bound is itself accepted
    past = str(p.type.max + 1) if p.type.max is not None else "1e400"
    for bad in ("nan", "inf", "-inf", past):
        with pytest.raises(SystemExit) as exc:
            MAINS[prog](_argv(cmd, name, [p.opts[0], bad]))
        err = capsys.readouterr().err
        assert exc.value.code == 2 and len(err.strip().splitlines()) == 1, (name, p.opts[0], bad, err)
        assert err.startswith(f"{prog}: error: ") and p.opts[0] in err
    assert list(tmp_path.iterdir()) == []  # refused before any work


@pytest.mark.parametrize("extra", [
    ["--tte", "99999999999999999999"], ["--tte", "0,-1"], ["--horizon", "1001"], ["--roi", "x99999999999999999999"],
    ["--flow-param", "poly_sigma=nan"], ["--flow-param", "poly_sigma=inf"], ["--flow-param", "pyr_scale=nan"],
    ["--flow-param", "winsize=99999999999999999999"],
])
def test_build_lists_and_flow_params_are_bounded_before_any_work(extra, capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        lcprep_main(["build", str(tmp_path / "none"), "--out", str(tmp_path / "out"), *extra])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and len(err.strip().splitlines()) == 1 and err.startswith("lcprep: error: "), err
    assert extra[0] in err and not (tmp_path / "out").exists()


def _out_params():
    for prog, group in GROUPS.items():
        for name, cmd in _commands(group):
            for p in cmd.params:
                if isinstance(p.type, OutPath):
                    yield prog, name, cmd, p


OUTS = list(_out_params())


def test_every_command_that_writes_checks_where_before_any_work():
    named = {f"{prog} {name}" for prog, name, _, _ in OUTS}
    writers = {"lcprep build", "lcprep synth", "lcprep export-mcap", "lcprep preview", "lcprep pull",
               "lctrain fit", "lctrain eval", "lctrain grid", "lctrain predict", "lctrain anticipation",
               "lctrain export"}
    assert writers <= named, writers - named


@pytest.mark.parametrize("prog, name, cmd, p", OUTS, ids=_ids(OUTS))
def test_an_out_that_is_a_file_or_under_a_file_is_one_line_and_exit_2(prog, name, cmd, p, capsys,
                                                                      monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "file").write_bytes(b"x")
    (tmp_path / "folder").mkdir()
    for out in ["file/sub", "file/sub/deeper", "file" if p.type.folder else "folder"]:
        argv = _argv(cmd, name, [p.opts[0], out] if isinstance(p, click.Option) else [])
        if isinstance(p, click.Argument):  # this argument's placeholder becomes the bad path
            places = [j for j, a in enumerate(argv) if a == "ARG"]
            argv[places[[q for q in cmd.params if isinstance(q, click.Argument)].index(p)]] = out
        with pytest.raises(SystemExit) as exc:
            MAINS[prog](argv)
        err = capsys.readouterr().err
        assert exc.value.code == 2 and len(err.strip().splitlines()) == 1, (argv, err)
        assert out in err and ("file" in err or "folder" in err), err
    assert sorted(x.name for x in tmp_path.iterdir()) == ["file", "folder"]


def test_a_model_that_cannot_be_built_for_the_data_is_one_line(tmp_path, capsys):
    from lctrain_fixtures import write_dataset

    ds = write_dataset(tmp_path / "ds", n_train=2, n_val=2, train_shards=1, val_shards=1, horizon=4, size=32)
    with pytest.raises(SystemExit) as exc:
        lctrain_main(["fit", str(ds), "--horizon", "4", "--flow-fields", "2", "--epochs", "1", "--workers", "0",
                      "--quiet", "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and len(err.strip().splitlines()) == 1, err
    assert "input_size 32 is too small for CNN-M" in err
