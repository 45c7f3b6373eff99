"""Anticipation metrics on hand-written predictions tables whose answers are known."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from minidrive import write_mini_drive

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")

from lcprep.errors import ConfigError, FormatError  # noqa: E402
from lctrain.anticipation.score import (  # noqa: E402
    Event,
    Predictions,
    earliest_within,
    episodes,
    evaluate,
    read_predictions,
    row_classes,
    threshold_curve,
)

NLC, LLC, RLC = (0.8, 0.1, 0.1), (0.1, 0.8, 0.1), (0.1, 0.1, 0.8)


def table(tracks: dict[tuple[str, int], dict[int, tuple[float, float, float]]], frames: range,
          default=NLC) -> Predictions:
    """Rows for every frame of ``frames`` of each track; ``tracks`` overrides some frames."""
    d, t, f, p = [], [], [], []
    for (drive, tid), over in tracks.items():
        for fr in frames:
            d.append(drive)
            t.append(tid)
            f.append(fr)
            p.append(over.get(fr, default))
    return Predictions.from_columns(d, t, f, np.array(p))


def run(tracks, events, frames=range(0, 200), **kw):
    return evaluate(table(tracks, frames), events, **kw)


def test_llc_episode_from_fe_minus_15_gives_1_5_s() -> None:
    fe = 100
    res = run({("r1d1", 7): {f: LLC for f in range(fe - 15, fe + 1)}}, [Event("r1d1", 7, 3, fe)])
    (o,) = res.outcomes
    assert (o.status, o.anticipation_s, o.wrong_direction, o.episode_start) == ("anticipated", 1.5, False, fe - 15)
    s = res.summary
    assert (s["recall"], s["false_alarms"], s["anticipation_s"]["median"]) == (1.0, 0, 1.5)


def test_one_stray_rlc_episode_on_a_vehicle_with_no_event_is_one_false_alarm() -> None:
    res = run({("r1d1", 7): {}, ("r1d1", 8): {f: RLC for f in range(50, 58)}}, [])
    s = res.summary
    assert s["episodes"] == 1 and s["false_alarms"] == 1
    rows = 2 * 200
    assert s["predicted_hours"] == pytest.approx(rows / 10 / 3600)
    assert s["false_alarms_per_hour"] == pytest.approx(1 / (rows / 36000))
    assert s["recall"] is None and s["events"] == 0


def test_missed_wrong_direction_and_too_early() -> None:
    fe = 100
    tracks = {
        ("r1d1", 1): {},  # nothing: missed
        ("r1d1", 2): {f: RLC for f in range(90, 101)},  # other class only: missed, wrong direction
        ("r1d1", 3): {**{f: RLC for f in range(70, 80)}, **{f: LLC for f in range(85, 101)}},  # wrong first, then right
        ("r1d1", 4): {f: LLC for f in range(40, 101)},  # starts before fe - 4 s: missed, and a false alarm
    }
    events = [Event("r1d1", tid, 3, fe) for tid in (1, 2, 3, 4)]
    res = run(tracks, events)
    by = {o.track_id: o for o in res.outcomes}
    assert (by[1].status, by[1].wrong_direction, by[1].first_episode) == ("missed", False, None)
    assert (by[2].status, by[2].wrong_direction, by[2].first_episode) == ("missed", True, "RLC")
    assert (by[3].status, by[3].anticipation_s, by[3].wrong_direction) == ("anticipated", 1.5, True)
    assert by[4].status == "missed"
    s = res.summary
    assert (s["anticipated"], s["missed"], s["wrong_direction"]) == (1, 3, 2)
    # unmatched: the RLC of track 2, the RLC of track 3, the early LLC of track 4
    assert s["false_alarms"] == 3
    assert s["recall"] == 0.25


def test_lookahead_bounds_are_inclusive() -> None:
    fe = 100
    res = run({("r1d1", 1): {f: RLC for f in range(60, 101)}}, [Event("r1d1", 1, 4, fe)], lookahead_s=4.0)
    assert res.outcomes[0].anticipation_s == 4.0
    res = run({("r1d1", 1): {f: RLC for f in range(59, 101)}}, [Event("r1d1", 1, 4, fe)], lookahead_s=4.0)
    assert res.outcomes[0].status == "missed"
    res = run({("r1d1", 1): {100: RLC}}, [Event("r1d1", 1, 4, fe)])
    assert res.outcomes[0].anticipation_s == 0.0


def test_threshold_rule() -> None:
    p = np.array([[0.5, 0.3, 0.2], [0.4, 0.25, 0.35], [0.2, 0.4, 0.4], [0.9, 0.05, 0.05]])
    assert row_classes(p).tolist() == [0, 0, 1, 0]
    assert row_classes(p, 0.3).tolist() == [1, 2, 1, 0]
    assert row_classes(p, 0.5).tolist() == [0, 0, 0, 0]
    weak = (0.5, 0.35, 0.15)
    res_argmax = run({("r1d1", 1): {f: weak for f in range(80, 101)}}, [Event("r1d1", 1, 3, 100)])
    res_t = run({("r1d1", 1): {f: weak for f in range(80, 101)}}, [Event("r1d1", 1, 3, 100)], threshold=0.3)
    assert res_argmax.outcomes[0].status == "missed"
    assert res_t.outcomes[0].anticipation_s == 2.0


def test_operating_points_compare_models_at_one_false_alarm_rate() -> None:
    # A weak early call (p_LLC 0.45, the argmax) from fe - 30 and a strong one from fe - 10; the
    # same weak blip on another vehicle is a false alarm that only the weak rows raise.
    weak, fe = (0.3, 0.45, 0.25), 100
    tracks = {("r1d1", 1): {f: (weak if f < fe - 10 else LLC) for f in range(fe - 30, fe + 1)},
              ("r1d1", 2): {f: weak for f in range(50, 56)}}
    pred, events = table(tracks, range(0, 200)), [Event("r1d1", 1, 3, fe)]
    s = evaluate(pred, events).summary
    assert (s["anticipation_s"]["median"], s["false_alarms"]) == (3.0, 1)
    curve = {p["threshold"]: p for p in threshold_curve(pred, events, 4.0)}
    assert (curve[0.5]["median_anticipation_s"], curve[0.5]["false_alarms"], curve[0.5]["recall"]) == (1.0, 0, 1.0)
    assert curve[0.45]["median_anticipation_s"] == 3.0 and curve[0.45]["false_alarms"] == 1
    assert curve[0.85]["median_anticipation_s"] is None and curve[0.85]["recall"] == 0.0
    # At the argmax's own rate the argmax rule is the earliest; with no false alarm allowed, the
    # lowest threshold that raises none (0.5) is, at 1.0 s.
    assert earliest_within(s, list(curve.values()), s["false_alarms_per_hour"]) == {
        "threshold": None, "false_alarms_per_hour": s["false_alarms_per_hour"], "recall": 1.0,
        "median_anticipation_s": 3.0}
    assert earliest_within(s, list(curve.values()), 0.0)["threshold"] == 0.5
    assert earliest_within(s, [], 0.0) is None


def test_stride_two_runs_and_hours() -> None:
    pred = table({("r1d1", 1): {f: LLC for f in range(80, 101)}}, range(0, 200, 2))
    assert pred.stride() == 2
    (ep,) = episodes(pred)
    assert (ep.start, ep.end, ep.rows) == (80, 100, 11)
    res = evaluate(pred, [Event("r1d1", 1, 3, 100)])
    assert res.summary["predicted_hours"] == pytest.approx(100 * 2 / 36000)
    # a missing row ends the run
    d = [x for x in pred.drive]
    keep = pred.frame != 90
    gap = Predictions.from_columns(np.array(d)[keep], pred.track_id[keep], pred.frame[keep], pred.probs[keep])
    assert [(e.start, e.end) for e in episodes(gap)] == [(80, 88), (92, 100)]


def test_duplicate_rows_and_bad_probabilities_are_refused() -> None:
    with pytest.raises(FormatError, match="twice"):
        Predictions.from_columns(["r1d1", "r1d1"], [1, 1], [5, 5], np.array([NLC, NLC]))
    with pytest.raises(FormatError, match="0..1"):
        Predictions.from_columns(["r1d1"], [1], [5], np.array([[0.5, 0.7, -0.2]]))


def write_table(path: Path, rows: list[tuple[str, int, int, tuple[float, float, float]]], drop: str | None = None):
    cols = {"drive": [r[0] for r in rows], "track_id": [r[1] for r in rows], "frame": [r[2] for r in rows],
            "p_NLC": [r[3][0] for r in rows], "p_LLC": [r[3][1] for r in rows], "p_RLC": [r[3][2] for r in rows]}
    if drop:
        del cols[drop]
    pq.write_table(pa.table(cols), path)


def test_read_predictions_errors(tmp_path: Path) -> None:
    write_table(tmp_path / "t.parquet", [("r1d1", 1, 5, NLC)], drop="p_RLC")
    with pytest.raises(FormatError, match="missing p_RLC"):
        read_predictions(tmp_path / "t.parquet")
    (tmp_path / "x.parquet").write_bytes(b"not parquet")
    with pytest.raises(FormatError, match="Parquet"):
        read_predictions(tmp_path / "x.parquet")
    with pytest.raises(ConfigError, match="no such predictions table"):
        read_predictions(tmp_path / "absent.parquet")


def test_cli_on_a_drive_writes_the_report(tmp_path: Path, capsys) -> None:
    from lctrain.cli import main

    root = tmp_path / "drives"
    write_mini_drive(root, 1, 1, n_frames=120)  # track 1 LLC at fe 60, track 2 RLC at fe 90
    rows = []
    for tid in (1, 2, 3):
        for f in range(30, 110):
            p = NLC
            if tid == 1 and 45 <= f <= 60:
                p = LLC
            if tid == 3 and 70 <= f <= 75:
                p = RLC
            rows.append(("r1d1", tid, f, p))
    write_table(tmp_path / "pred.parquet", rows)
    out = tmp_path / "rep"
    main(["anticipation", str(tmp_path / "pred.parquet"), str(root), "--out", str(out)])
    line = capsys.readouterr().out
    assert "1/2 events anticipated" in line and "1 false alarms" in line
    rep = json.loads((out / "report.json").read_text())
    ev = {e["track_id"]: e for e in rep["events"]}
    assert ev[1]["anticipation_s"] == 1.5 and ev[1]["class_name"] == "LLC"
    assert ev[2]["status"] == "missed" and ev[2]["class_name"] == "RLC"
    assert rep["summary"]["false_alarms"] == 1 and rep["false_alarms"][0]["track_id"] == 3
    assert rep["summary"]["false_alarms_per_hour"] == pytest.approx(1 / (len(rows) / 36000))
    assert set(rep["definitions"]) >= {"episode", "anticipated", "missed", "wrong_direction", "false_alarm"}
    curve = rep["curves"]["recall_vs_anticipation_s"]
    assert curve[0] == {"anticipation_s": 0.0, "recall": 0.5}
    assert {"anticipation_s": 1.5, "recall": 0.5} in curve and {"anticipation_s": 1.6, "recall": 0.0} in curve
    assert len(rep["curves"]["false_alarms_vs_threshold"]) == 19
    md = (out / "report.md").read_text()
    assert "| r1d1 | 1 | LLC | 60 | anticipated | 1.50 |" in md
    pngs = {n: (out / n).read_bytes() for n in ("recall_vs_anticipation.png", "false_alarms_vs_threshold.png")}
    assert all(b[:8] == b"\x89PNG\r\n\x1a\n" for b in pngs.values())
    # deterministic: the same input gives the same bytes
    main(["anticipation", str(tmp_path / "pred.parquet"), str(root), "--out", str(tmp_path / "rep2")])
    assert all((tmp_path / "rep2" / n).read_bytes() == b for n, b in pngs.items())
    assert (tmp_path / "rep2" / "report.json").read_bytes() == (out / "report.json").read_bytes()


def test_cli_refuses_drives_not_given_and_counts_drives_without_rows(tmp_path: Path, capsys) -> None:
    from lctrain.cli import main

    root = tmp_path / "drives"
    write_mini_drive(root, 1, 1, n_frames=40)
    write_mini_drive(root, 1, 2, n_frames=40)
    write_table(tmp_path / "ok.parquet", [("r1d1", 3, 5, NLC)])
    main(["anticipation", str(tmp_path / "ok.parquet"), str(root), "--out", str(tmp_path / "ok")])
    rep = json.loads((tmp_path / "ok" / "report.json").read_text())
    assert rep["summary"]["drives_without_rows"] == ["r1d2"]
    assert rep["summary"]["events"] == 4 and rep["summary"]["uncovered"] == 4  # two events per mini drive
    assert "0/4 events anticipated" in capsys.readouterr().out
    write_table(tmp_path / "pred.parquet", [("r9d9", 1, 5, NLC)])
    with pytest.raises(SystemExit) as exc:
        main(["anticipation", str(tmp_path / "pred.parquet"), str(root), "--out", str(tmp_path / "o")])
    assert exc.value.code == 2
    with pytest.raises(SystemExit) as exc:
        main(["anticipation", str(tmp_path / "pred.parquet"), str(root), "--out", str(tmp_path / "o"),
              "--threshold", "1.5"])
    assert exc.value.code == 2
