"""How early a predictions table anticipates the labelled lane changes, and how often it cries wolf.

Definitions (docs/predict.md; recorded in report.json):

- A row is one (drive, track, frame) prediction. Its class is the argmax of (p_NLC, p_LLC,
  p_RLC), or, with a threshold T, LLC or RLC when ``p_c >= T`` (the larger when both are, LLC on a
  tie) and NLC otherwise.
- An *episode* is a maximal run of consecutive predicted frames of one track with the same class
  LLC or RLC. Consecutive means frames ``stride`` apart, the table's stride being the smallest
  frame step between rows of one track (1 for ``lctrain predict --stride 1``); a missing row ends
  the run.
- An LLC/RLC event (lane_changes.txt type 3/4) of that track at event frame fe is *anticipated*
  by the earliest episode of its class that starts in ``[fe - lookahead, fe]`` (lookahead in
  seconds, times 10 frames per second); its anticipation time is ``(fe - episode start) / 10`` s.
  An event with no such episode is *missed*. An event whose first episode starting in that
  interval is of the other class counts as *wrong direction* (whether or not an episode of its own
  class follows).
- Every episode that anticipates no event is a *false alarm*; the false-alarm rate is per hour of
  predicted vehicle time, rows x stride / 10 / 3600 (rows / 36000 at stride 1).

Pure numpy: no torch, so users can evaluate tables of their own models with it.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lcprep.errors import ConfigError, FormatError

FPS = 10.0  # PREVENTION label frames per second
CLASSES = ("NLC", "LLC", "RLC")
PROB_COLUMNS = ("p_NLC", "p_LLC", "p_RLC")
COLUMNS = ("drive", "track_id", "frame", *PROB_COLUMNS)
EVENT_CLASS = {3: 1, 4: 2}  # lane_changes.txt type -> class (LLC, RLC)
THRESHOLDS = tuple(round(0.05 * i, 2) for i in range(1, 20))  # 0.05 .. 0.95 for the false-alarm curve

DEFINITIONS = {
    "row_class": "argmax of p_NLC, p_LLC, p_RLC; with a threshold T: LLC or RLC when p >= T (the larger "
                 "when both, LLC on a tie), else NLC",
    "episode": "maximal run of consecutive predicted frames (stride apart) of one track with the same class "
               "LLC or RLC",
    "anticipated": "an LLC/RLC event is anticipated by the earliest episode of its class starting in "
                   "[fe - lookahead, fe]; anticipation time = (fe - episode start) / 10 s",
    "missed": "an event with no episode of its class starting in [fe - lookahead, fe]",
    "wrong_direction": "an event whose first episode starting in [fe - lookahead, fe] is of the other class",
    "false_alarm": "an episode that anticipates no event",
    "false_alarms_per_hour": "false alarms / (rows x stride / 10 / 3600) hours of predicted vehicle time",
}


@dataclass
class Predictions:
    """A predictions table, sorted by (drive, track_id, frame)."""

    drive: np.ndarray  # str
    track_id: np.ndarray  # int64
    frame: np.ndarray  # int64
    probs: np.ndarray  # (n, 3) float

    def __len__(self) -> int:
        return len(self.frame)

    @classmethod
    def from_columns(cls, drive: Sequence[str], track_id: Sequence[int], frame: Sequence[int],
                     probs: np.ndarray, where: str = "predictions") -> Predictions:
        d = np.asarray(drive, dtype=str)
        t = np.asarray(track_id, dtype=np.int64)
        f = np.asarray(frame, dtype=np.int64)
        p = np.asarray(probs, dtype=np.float64).reshape(-1, 3)
        if not len(d) == len(t) == len(f) == len(p):
            raise FormatError(where, None, f"{len(d)}/{len(t)}/{len(f)}/{len(p)} values", "columns of one length")
        if len(p) and not (np.isfinite(p).all() and (p >= 0).all() and (p <= 1).all()):
            raise FormatError(where, None, "a probability outside 0..1 or not finite", "p_* within 0..1")
        order = np.lexsort((f, t, d))
        out = cls(d[order], t[order], f[order], p[order])
        same = ((out.drive[1:] == out.drive[:-1]) & (out.track_id[1:] == out.track_id[:-1])
                & (out.frame[1:] == out.frame[:-1]))
        if same.any():
            i = int(np.argmax(same))
            raise FormatError(where, None, f"{out.drive[i]} track {out.track_id[i]} frame {out.frame[i]} twice",
                              "one row per (drive, track_id, frame)")
        return out

    def drives(self) -> list[str]:
        return sorted(set(self.drive.tolist()))

    def stride(self) -> int:
        """The smallest frame step between consecutive rows of one track (1 if none)."""
        if len(self) < 2:
            return 1
        same = (self.drive[1:] == self.drive[:-1]) & (self.track_id[1:] == self.track_id[:-1])
        steps = np.diff(self.frame)[same]
        return int(steps.min()) if steps.size else 1


def read_predictions(path: str | Path) -> Predictions:
    """A Parquet table with the columns ``drive, track_id, frame, p_NLC, p_LLC, p_RLC`` (more are
    ignored); PATH may be the table or a ``lctrain predict`` output folder holding it."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(path)
    if path.is_dir():
        path = path / "predictions.parquet"
    if not path.is_file():
        raise ConfigError(f"{path}: no such predictions table (lctrain predict writes PRED/predictions.parquet)")
    try:
        table = pq.read_table(path)
    except (pa.ArrowException, OSError) as exc:
        raise FormatError(path, None, f"{type(exc).__name__}: {exc}"[:100], "a Parquet file") from None
    missing = [c for c in COLUMNS if c not in table.column_names]
    if missing:
        raise FormatError(path, None, ", ".join(table.column_names),
                          f"columns {', '.join(COLUMNS)} (missing {', '.join(missing)})")
    try:
        cols = {c: table.column(c).to_numpy(zero_copy_only=False) for c in COLUMNS}
        track = cols["track_id"].astype(np.int64, casting="safe")
        frame = cols["frame"].astype(np.int64, casting="safe")
        probs = np.stack([cols[c].astype(np.float64) for c in PROB_COLUMNS], axis=1)
    except (TypeError, ValueError) as exc:
        raise FormatError(path, None, str(exc)[:100], "integer track_id and frame, numeric p_* columns") from None
    return Predictions.from_columns([str(x) for x in cols["drive"]], track, frame, probs, str(path))


# ------------------------------------------------------------------------------------ episodes


def row_classes(probs: np.ndarray, threshold: float | None = None) -> np.ndarray:
    """Class per row: argmax, or with a threshold LLC/RLC when p >= T (see the module doc)."""
    probs = np.asarray(probs, dtype=np.float64).reshape(-1, 3)
    if threshold is None:
        return np.argmax(probs, axis=1)
    llc, rlc = probs[:, 1], probs[:, 2]
    out = np.zeros(len(probs), dtype=np.int64)
    out[(llc >= threshold) & (llc >= rlc)] = 1
    out[(rlc >= threshold) & (rlc > llc)] = 2
    return out


@dataclass(frozen=True)
class Episode:
    drive: str
    track_id: int
    cls: int  # 1 LLC, 2 RLC
    start: int  # first frame
    end: int  # last frame
    rows: int

    @property
    def class_name(self) -> str:
        return CLASSES[self.cls]


def episodes(pred: Predictions, threshold: float | None = None, stride: int | None = None) -> list[Episode]:
    """Every episode of the table, ordered by (drive, track, start)."""
    if len(pred) == 0:
        return []
    stride = pred.stride() if stride is None else stride
    cls = row_classes(pred.probs, threshold)
    n = len(pred)
    # A run breaks where the track changes, a frame is skipped, or the class changes.
    brk = np.ones(n, dtype=bool)
    brk[1:] = ((pred.drive[1:] != pred.drive[:-1]) | (pred.track_id[1:] != pred.track_id[:-1])
               | (np.diff(pred.frame) != stride) | (cls[1:] != cls[:-1]))
    starts = np.flatnonzero(brk)
    ends = np.append(starts[1:], n) - 1
    out = []
    for s, e in zip(starts.tolist(), ends.tolist(), strict=True):
        if cls[s] in (1, 2):
            out.append(Episode(str(pred.drive[s]), int(pred.track_id[s]), int(cls[s]), int(pred.frame[s]),
                               int(pred.frame[e]), e - s + 1))
    return out


# -------------------------------------------------------------------------------------- events


@dataclass(frozen=True)
class Event:
    drive: str
    track_id: int
    type: int
    fe: int

    @property
    def cls(self) -> int:
        return EVENT_CLASS[self.type]

    @property
    def class_name(self) -> str:
        return CLASSES[self.cls]


def events_of(drive: str, lane_changes: Iterable[Any]) -> list[Event]:
    """The LLC/RLC events of a drive's lane_changes.txt rows (exact repeats once)."""
    seen = {(int(e.id_d), int(e.type), int(e.fe)) for e in lane_changes if int(e.type) in EVENT_CLASS}
    return [Event(drive, t, ty, fe) for t, ty, fe in sorted(seen)]


@dataclass
class Outcome:
    drive: str
    track_id: int
    type: int
    class_name: str
    fe: int
    status: str  # anticipated | missed
    anticipation_s: float | None
    wrong_direction: bool
    episode_start: int | None  # start of the anticipating episode
    first_episode: str | None  # class of the first episode starting in the interval
    covered: bool  # the table has a row of this track in [fe - lookahead, fe]


@dataclass
class Evaluation:
    outcomes: list[Outcome]
    episodes: list[Episode]
    matched: list[bool]  # per episode: it anticipates an event
    rows: int
    stride: int
    lookahead_s: float
    threshold: float | None
    summary: dict[str, Any] = field(default_factory=dict)


def _quartiles(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"median": None, "q1": None, "q3": None}
    q1, med, q3 = np.quantile(np.asarray(values, dtype=np.float64), [0.25, 0.5, 0.75])
    return {"median": round(float(med), 6), "q1": round(float(q1), 6), "q3": round(float(q3), 6)}


def evaluate(pred: Predictions, events: Sequence[Event], lookahead_s: float = 4.0,
             threshold: float | None = None, fps: float = FPS) -> Evaluation:
    """Outcome of every event, every episode matched or a false alarm, and the summary."""
    if not lookahead_s > 0:
        raise ConfigError(f"--lookahead {lookahead_s}: expected seconds > 0")
    if threshold is not None and not 0 < threshold <= 1:
        raise ConfigError(f"--threshold {threshold}: expected a probability in (0, 1]")
    stride = pred.stride()
    eps = episodes(pred, threshold, stride)
    by_track: dict[tuple[str, int], list[int]] = defaultdict(list)
    for i, ep in enumerate(eps):
        by_track[(ep.drive, ep.track_id)].append(i)  # already ordered by start
    rows_of: dict[tuple[str, int], np.ndarray] = {}  # frames of each track (rows are sorted)
    if len(pred):
        change = np.ones(len(pred), dtype=bool)
        change[1:] = (pred.drive[1:] != pred.drive[:-1]) | (pred.track_id[1:] != pred.track_id[:-1])
        starts = np.flatnonzero(change).tolist()
        for a, b in zip(starts, [*starts[1:], len(pred)], strict=True):
            rows_of[(str(pred.drive[a]), int(pred.track_id[a]))] = pred.frame[a:b]
    window = int(round(lookahead_s * fps))
    matched = [False] * len(eps)
    outcomes = []
    for ev in sorted(events, key=lambda e: (e.drive, e.track_id, e.fe, e.type)):
        lo, hi = ev.fe - window, ev.fe
        inside = [i for i in by_track.get((ev.drive, ev.track_id), []) if lo <= eps[i].start <= hi]
        own = [i for i in inside if eps[i].cls == ev.cls]
        frames = rows_of.get((ev.drive, ev.track_id))
        covered = frames is not None and bool(np.any((frames >= lo) & (frames <= hi)))
        first = eps[inside[0]].class_name if inside else None
        if own:
            i = own[0]
            matched[i] = True
            outcomes.append(Outcome(ev.drive, ev.track_id, ev.type, ev.class_name, ev.fe, "anticipated",
                                    round((ev.fe - eps[i].start) / fps, 6), first != ev.class_name,
                                    eps[i].start, first, covered))
        else:
            outcomes.append(Outcome(ev.drive, ev.track_id, ev.type, ev.class_name, ev.fe, "missed", None,
                                    first is not None and first != ev.class_name, None, first, covered))
    res = Evaluation(outcomes, eps, matched, len(pred), stride, float(lookahead_s), threshold)
    res.summary = summarise(res, fps)
    return res


def summarise(res: Evaluation, fps: float = FPS) -> dict[str, Any]:
    times = [o.anticipation_s for o in res.outcomes if o.anticipation_s is not None]
    n = len(res.outcomes)
    hours = res.rows * res.stride / fps / 3600.0
    false_alarms = sum(1 for m in res.matched if not m)
    by_class = {}
    for c in ("LLC", "RLC"):
        mine = [o for o in res.outcomes if o.class_name == c]
        hit = sum(o.status == "anticipated" for o in mine)
        by_class[c] = {"events": len(mine), "anticipated": hit, "recall": hit / len(mine) if mine else None}
    return {
        "events": n,
        "anticipated": len(times),
        "missed": n - len(times),
        "wrong_direction": sum(o.wrong_direction for o in res.outcomes),
        "uncovered": sum(not o.covered for o in res.outcomes),
        "recall": len(times) / n if n else None,
        "anticipation_s": _quartiles(times),
        "episodes": len(res.episodes),
        "false_alarms": false_alarms,
        "predicted_hours": round(hours, 9),
        "false_alarms_per_hour": false_alarms / hours if hours > 0 else None,
        "rows": res.rows,
        "stride": res.stride,
        "lookahead_s": res.lookahead_s,
        "threshold": res.threshold,
        "by_class": by_class,
    }


def recall_curve(res: Evaluation, step_s: float = 0.1) -> list[tuple[float, float | None]]:
    """(t, fraction of events anticipated at least t seconds ahead) for t = 0 .. lookahead."""
    n = len(res.outcomes)
    times = np.asarray([o.anticipation_s for o in res.outcomes if o.anticipation_s is not None], dtype=np.float64)
    ts = np.round(np.arange(0.0, res.lookahead_s + step_s / 2, step_s), 6)
    return [(float(t), (float(np.sum(times >= t - 1e-9)) / n) if n else None) for t in ts]


def threshold_curve(pred: Predictions, events: Sequence[Event], lookahead_s: float,
                    thresholds: Sequence[float] = THRESHOLDS) -> list[dict[str, Any]]:
    """False alarms per hour, recall and median anticipation of the thresholded rule at each
    threshold: the model's operating curve, so that two models can be compared at one false-alarm
    rate rather than each at its own argmax."""
    out = []
    for t in thresholds:
        s = evaluate(pred, events, lookahead_s, float(t)).summary
        out.append({"threshold": float(t), "false_alarms_per_hour": s["false_alarms_per_hour"],
                    "false_alarms": s["false_alarms"], "recall": s["recall"],
                    "median_anticipation_s": s["anticipation_s"]["median"]})
    return out


def earliest_within(summary: Mapping[str, Any], curve: Sequence[Mapping[str, Any]],
                    false_alarms_per_hour: float) -> dict[str, Any] | None:
    """The operating point (the argmax rule or a threshold of ``curve``) with the largest median
    anticipation among those at no more than ``false_alarms_per_hour``; ties go to the higher
    recall, then to the argmax rule and the lower threshold. None when no point qualifies."""
    points = [{"threshold": None, "false_alarms_per_hour": summary["false_alarms_per_hour"],
               "recall": summary["recall"], "median_anticipation_s": summary["anticipation_s"]["median"]},
              *curve]
    ok = [p for p in points if p["false_alarms_per_hour"] is not None and p.get("median_anticipation_s") is not None
          and p["false_alarms_per_hour"] <= false_alarms_per_hour]
    if not ok:
        return None
    best = max(ok, key=lambda p: (p["median_anticipation_s"], p["recall"] or 0.0,
                                  -(p["threshold"] if p["threshold"] is not None else 0.0)))
    return {k: best[k] for k in ("threshold", "false_alarms_per_hour", "recall", "median_anticipation_s")}


def check_drives(pred: Predictions, given: Mapping[str, Any], where: str) -> list[str]:
    """Every drive of the table must be among the given drives (else the events it is measured
    against are not its own). Returns the given drives with no rows (a drive whose tracks are all
    shorter than the horizon has none): their events count, as missed and not covered."""
    extra = sorted(set(pred.drives()) - set(given))
    if extra:
        raise ConfigError(f"{where}: has predictions for drive(s) {', '.join(extra)} that are not among the "
                          f"DRIVE_OR_ROOT arguments ({', '.join(sorted(given)) or 'none'})")
    return sorted(set(given) - set(pred.drives()))


def report_dict(res: Evaluation, curve_thresholds: list[dict[str, Any]], source: str) -> dict[str, Any]:
    return {
        "format": "lctrain-anticipation",
        "format_version": 1,
        "predictions": source,
        "definitions": DEFINITIONS,
        "summary": res.summary,
        "events": [asdict(o) for o in res.outcomes],
        "false_alarms": [asdict(e) | {"class_name": e.class_name}
                         for e, m in zip(res.episodes, res.matched, strict=True) if not m],
        "curves": {
            "recall_vs_anticipation_s": [{"anticipation_s": t, "recall": r} for t, r in recall_curve(res)],
            "false_alarms_vs_threshold": curve_thresholds,
        },
    }
