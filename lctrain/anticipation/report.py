"""`lctrain anticipation` as a library: a predictions table + the drives' labels -> REPORT/.

REPORT/report.json (definitions, summary, every event, every false alarm, both curves),
REPORT/report.md (the same for people), REPORT/recall_vs_anticipation.png and
REPORT/false_alarms_vs_threshold.png. Every file is written whole, then renamed into place.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from lcprep.errors import ConfigError
from lcprep.io import atomic_write_bytes, atomic_write_json
from lctrain.fit.report import figure_png

from .score import (
    Evaluation,
    Event,
    Predictions,
    check_drives,
    evaluate,
    events_of,
    read_predictions,
    report_dict,
    threshold_curve,
)

RECALL_PNG = "recall_vs_anticipation.png"
FALSE_ALARM_PNG = "false_alarms_vs_threshold.png"


def drive_events(sources: Sequence[str | Path]) -> dict[str, list[Event]]:
    """drive name -> its LLC/RLC events, for every drive under the DRIVE_OR_ROOT arguments (only
    the label files are read: no video is needed)."""
    from lcprep.prevention import find_drives, read_lane_changes

    if not sources:
        raise ConfigError("no DRIVE_OR_ROOT given: name the drives the predictions are of")
    out: dict[str, list[Event]] = {}
    for src in sources:
        for files in find_drives(src, require_video=False):
            if files.name in out:
                raise ConfigError(f"drive {files.name} is given twice ({files.drive_dir})")
            rows, _ = read_lane_changes(files.lane_changes) if files.lane_changes else ([], 0)
            out[files.name] = events_of(files.name, rows)
    return out


def recall_png(rep: dict[str, Any]) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    pts = rep["curves"]["recall_vs_anticipation_s"]
    fig = Figure(figsize=(6.4, 4.0))
    ax = fig.add_subplot()
    ax.step([p["anticipation_s"] for p in pts], [p["recall"] or 0.0 for p in pts], where="post")
    s = rep["summary"]
    ax.set_xlabel("anticipation time t (s before the event frame fe)")
    ax.set_ylabel("recall: fraction of events anticipated ≥ t s ahead")
    ax.set_ylim(0, 1.02)
    ax.set_xlim(0, s["lookahead_s"])
    rule = "argmax" if s["threshold"] is None else f"p >= {s['threshold']:g}"
    ax.set_title(f"{s['anticipated']}/{s['events']} events anticipated ({rule})")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return figure_png(fig)


def false_alarm_png(rep: dict[str, Any]) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    pts = rep["curves"]["false_alarms_vs_threshold"]
    # constrained layout with the legend outside, under the axes: it covers neither data nor title
    fig = Figure(figsize=(6.4, 4.2), layout="constrained")
    ax = fig.add_subplot()
    xs = [p["threshold"] for p in pts]
    (fa,) = ax.plot(xs, [p["false_alarms_per_hour"] or 0.0 for p in pts], marker="o", color="tab:blue",
                    label="false alarms per hour (left)")
    ax.set_xlabel("threshold T on p_LLC / p_RLC (probability)")
    ax.set_ylabel("false alarms per hour of vehicle time", color="tab:blue")
    ax.set_xlim(0, 1)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax2 = ax.twinx()
    (rc,) = ax2.plot(xs, [p["recall"] or 0.0 for p in pts], color="tab:orange", linestyle="--",
                     label="recall (right)")
    ax2.set_ylabel("recall (fraction of events anticipated)", color="tab:orange")
    ax2.set_ylim(0, 1.02)
    ax.set_title("false alarms and recall against the threshold")
    fig.legend(handles=[fa, rc], loc="outside lower center", ncol=2, frameon=False)
    return figure_png(fig)


def _f(v: Any, digits: int = 2) -> str:
    return "-" if v is None else (f"{v:.{digits}f}" if isinstance(v, float) else str(v))


def markdown(rep: dict[str, Any]) -> str:
    s = rep["summary"]
    a = s["anticipation_s"]
    rule = "argmax" if s["threshold"] is None else f"p_c >= {s['threshold']:g}"
    lines = [
        "# Anticipation report",
        "",
        f"Predictions `{rep['predictions']}`; rule {rule}; lookahead {s['lookahead_s']:g} s; stride {s['stride']}.",
        "",
        "| measure | value |",
        "|---|---|",
        f"| events (LLC + RLC) | {s['events']} |",
        f"| anticipated | {s['anticipated']} |",
        f"| missed | {s['missed']} |",
        f"| wrong direction | {s['wrong_direction']} |",
        f"| recall | {_f(s['recall'], 3)} |",
        f"| anticipation time median (q1 - q3), s | {_f(a['median'])} ({_f(a['q1'])} - {_f(a['q3'])}) |",
        f"| episodes | {s['episodes']} |",
        f"| false alarms | {s['false_alarms']} |",
        f"| predicted vehicle time, h | {s['predicted_hours']:.4f} |",
        f"| false alarms per hour | {_f(s['false_alarms_per_hour'], 1)} |",
        f"| events with no prediction in their interval | {s['uncovered']} |",
        f"| drives (without any row) | {len(s.get('drives', []))} "
        f"({', '.join(s.get('drives_without_rows', [])) or 'none'}) |",
        "",
        "## Definitions",
        "",
        *[f"- **{k}**: {v}" for k, v in rep["definitions"].items()],
        "",
        "## Events",
        "",
        "| drive | track | type | fe | outcome | anticipation, s | first episode |",
        "|---|---|---|---|---|---|---|",
    ]
    for e in rep["events"]:
        outcome = e["status"] + (" (wrong direction first)" if e["wrong_direction"] else "")
        lines.append(f"| {e['drive']} | {e['track_id']} | {e['class_name']} | {e['fe']} | {outcome} | "
                     f"{_f(e['anticipation_s'])} | {e['first_episode'] or '-'} |")
    lines += ["", "## Operating points", "",
              "The rule at each threshold T (LLC or RLC when its p >= T), beside the argmax rule above.", "",
              "| threshold | recall | median anticipation, s | false alarms per hour |", "|---|---|---|---|"]
    for p in rep["curves"]["false_alarms_vs_threshold"]:
        lines.append(f"| {p['threshold']:g} | {_f(p['recall'], 3)} | {_f(p.get('median_anticipation_s'))} | "
                     f"{_f(p['false_alarms_per_hour'], 1)} |")
    lines += ["", f"Curves: `{RECALL_PNG}`, `{FALSE_ALARM_PNG}`.", ""]
    return "\n".join(lines)


def summary_line(rep: dict[str, Any]) -> str:
    s = rep["summary"]
    a = s["anticipation_s"]
    return (f"anticipation: {s['anticipated']}/{s['events']} events anticipated (recall {_f(s['recall'], 3)}), "
            f"median {_f(a['median'])} s ahead (q1 {_f(a['q1'])}, q3 {_f(a['q3'])}), "
            f"{s['wrong_direction']} wrong direction, {s['false_alarms']} false alarms "
            f"({_f(s['false_alarms_per_hour'], 1)} per hour of vehicle time)")


def write_report(res: Evaluation, pred: Predictions, events: list[Event], out: str | Path,
                 source: str) -> dict[str, Any]:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rep = report_dict(res, threshold_curve(pred, events, res.lookahead_s), source)
    atomic_write_bytes(out / RECALL_PNG, recall_png(rep))
    atomic_write_bytes(out / FALSE_ALARM_PNG, false_alarm_png(rep))
    atomic_write_bytes(out / "report.md", markdown(rep).encode())
    atomic_write_json(out / "report.json", rep, indent=1, ensure_ascii=True, allow_nan=True)
    return rep


def run(predictions: str | Path, sources: Sequence[str | Path], out: str | Path, lookahead_s: float = 4.0,
        threshold: float | None = None) -> dict[str, Any]:
    """`lctrain anticipation`: evaluate a predictions table against the drives' lane_changes.txt."""
    pred = read_predictions(predictions)
    by_drive = drive_events(sources)
    absent = check_drives(pred, by_drive, str(predictions))
    events = [e for evs in by_drive.values() for e in evs]
    res = evaluate(pred, events, lookahead_s, threshold)
    res.summary["drives"] = sorted(by_drive)
    res.summary["drives_without_rows"] = absent
    return write_report(res, pred, events, out, Path(predictions).name)
