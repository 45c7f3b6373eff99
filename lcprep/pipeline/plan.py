"""The planner: from a parsed drive and a build config to the windows to cut, per TTE. No pixels.

``plan_drive(drive, config)`` returns ``{tte: TtePlan(windows, skipped)}``: for every requested TTE
the windows to emit (sorted by key) and the windows that could not be emitted, each with a reason.
A window is ``config.horizon`` label frames of one track ending at ``last``; it does not depend on
the ROI scale, so one plan serves every scale of the build.

Positives (LLC/RLC): for each event of a type in ``config.event_types`` and each TTE tau, the window
ending at ``fe - tau``, and with ``config.jitter = J`` also those ending 1..J frames earlier.

Negatives (NLC): window ends on a stride (``config.nlc_stride``) along each track of a kept category,
the first window starting at the track's first frame; a candidate is kept only when no lane change
of that vehicle (any type, ``[f0, ff]``) overlaps ``[first - margin, last + tau + margin]``. Of the
valid candidates at most ``config.nlc_per_track`` (0 = all) are taken, spread evenly along the track.
An NLC candidate that fails a check is recorded as skipped only when the track then has fewer
windows than the cap, i.e. only when the failure cost a window (otherwise every long track with a
gap would flood the skipped counts with windows nobody asked for).

A window needs the vehicle in all its frames: runs of up to ``config.max_gap`` missing detections
are filled by linear interpolation of the box (``Window.interpolated``); the whole run counts, even
when only part of it lies inside the window.

Every window lists the other lane-change rows of its vehicle whose ``[f0, ff]`` overlaps it
(``Window.other_events``; only positives can have any, since NLC windows keep clear of events).
With ``config.positives_with_other_events = "skip"`` such positives are skipped
(``other-event-in-window``) instead of kept. Rows outside the documented values (``LaneChange.odd``:
a type outside 1..6 or a blinker outside {0, 1}) never make a positive; each is recorded once per
TTE as skipped (``odd-event-row``, naming its line), and still keeps NLC windows away.

Skip reasons: ``event-track-missing`` (event of a vehicle without a track), ``category-excluded``,
``before-video-start``, ``past-video-end`` (video frame = label frame + ``drive.frame_offset``,
checked against ``drive.n_frames``), ``track-too-short`` (the track spans fewer frames than the
horizon), ``outside-track`` (long enough, but the window runs past its first or last detection),
``gap`` (a run of missing detections longer than ``max_gap``). The extractor adds
``unreadable-frame`` and ``roi-too-large`` later.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple, TypeVar

import numpy as np

from lcprep.config import POSITIVE_TYPES, BuildConfig
from lcprep.errors import ConfigError, FormatError, LcprepError
from lcprep.pipeline.split import assign
from lcprep.pipeline.windows import Skipped, Window, sample_key
from lcprep.prevention.model import CLASS_NAMES, NLC, Drive, LaneChange, Track

T = TypeVar("T")
OTHER_EVENT_POLICIES = ("keep", "skip")  # positives whose window holds another event of the vehicle


class TtePlan(NamedTuple):
    windows: list[Window]  # sorted by key
    skipped: list[Skipped]  # sorted by key


DrivePlan = dict[int, TtePlan]  # tte -> plan of that TTE


# ----------------------------------------------------------------------------- window geometry


class Cut(NamedTuple):
    """Boxes of a window (``reason`` empty), or why there are none (``boxes`` None)."""

    boxes: np.ndarray | None
    interpolated: tuple[int, ...]
    reason: str
    detail: str


def cut_window(track: Track, first: int, last: int, max_gap: int) -> Cut:
    """Boxes of ``track`` for frames first..last, gaps interpolated, or the reason it cannot be done."""
    need = last - first + 1
    span = track.last - track.first + 1 if len(track) else 0
    if len(track) == 0 or first < track.first or last > track.last:
        where = f"track {track.track_id} spans frames {track.first}..{track.last}" if len(track) else (
            f"track {track.track_id} has no detections"
        )
        reason = "track-too-short" if span < need else "outside-track"
        return Cut(None, (), reason, f"{where}, window needs {first}..{last}")
    frames = track.frames
    # Detections bracketing the window: the last one at or before `first`, the first at or after `last`.
    lo = int(np.searchsorted(frames, first, side="right")) - 1
    hi = int(np.searchsorted(frames, last, side="left"))
    sub = frames[lo : hi + 1].astype(np.int64)
    runs = np.diff(sub) - 1
    if runs.size and int(runs.max()) > max_gap:
        j = int(np.argmax(runs))
        return Cut(
            None,
            (),
            "gap",
            f"{int(runs[j])} missing frames {int(sub[j]) + 1}..{int(sub[j + 1]) - 1} "
            f"(--max-gap {max_gap})",
        )
    if hi - lo == last - first and frames[lo] == first and frames[hi] == last:
        # every frame detected (the common case): no interpolation
        return Cut(np.array(track.box[lo : hi + 1], dtype=np.float64), (), "", "")
    want = np.arange(first, last + 1, dtype=np.int64)
    box = np.asarray(track.box[lo : hi + 1], dtype=np.float64)
    # float64 all the way to the ROI rounding: through float32, 206.5 became 206.49998 and the
    # half-up rule gave 206 (11 of ~22,000 frame ROIs of a synthetic build were 1 px off).
    boxes = np.stack([np.interp(want, sub, box[:, c]) for c in range(4)], axis=1)
    present = np.isin(want, sub)
    interpolated = tuple(int(f) for f in want[~present])
    return Cut(boxes, interpolated, "", "")


def _check(drive: Drive, track: Track, first: int, last: int, max_gap: int) -> Cut:
    """The video bounds first (video frame = label frame + drive.frame_offset), then the track."""
    off = drive.frame_offset
    if first + off < 0:
        detail = f"window starts at label frame {first} (video frame {first + off})"
        return Cut(None, (), "before-video-start", detail)
    if last + off >= drive.n_frames:
        detail = f"window ends at label frame {last} (video frame {last + off}), video has {drive.n_frames} frames"
        return Cut(None, (), "past-video-end", detail)
    return cut_window(track, first, last, max_gap)


# ----------------------------------------------------------------------------------- planning


def _unique_events(drive: Drive) -> list[LaneChange]:
    """Events with one row per (vehicle, event frame): exact repeats are dropped, conflicts raise."""
    seen: dict[tuple[int, int], LaneChange] = {}
    for ev in sorted(drive.events, key=lambda e: (e.line, e.id_d, e.fe)):
        k = (ev.id_d, ev.fe)
        prev = seen.get(k)
        if prev is None:
            seen[k] = ev
            continue
        same = (prev.id_l, prev.type, prev.f0, prev.ff, prev.blinker) == (
            ev.id_l,
            ev.type,
            ev.f0,
            ev.ff,
            ev.blinker,
        )
        if not same:
            path = drive.files.lane_changes or drive.name
            raise FormatError(
                path,
                ev.line or None,
                f"{ev.id_l} {ev.id_d} {ev.type} {ev.f0} {ev.fe} {ev.ff} {ev.blinker}",
                f"one event per vehicle and event frame (line {prev.line} already has vehicle "
                f"{ev.id_d} at frame {ev.fe})",
            )
    return list(seen.values())


def _busy_intervals(events: Iterable[LaneChange], margin: int) -> dict[int, list[tuple[int, int]]]:
    busy: dict[int, list[tuple[int, int]]] = {}
    for ev in events:
        lo, hi = min(ev.f0, ev.fe, ev.ff), max(ev.f0, ev.fe, ev.ff)
        busy.setdefault(ev.id_d, []).append((lo - margin, hi + margin))
    return busy


def _overlaps(intervals: list[tuple[int, int]], lo: int, hi: int) -> bool:
    return any(a <= hi and lo <= b for a, b in intervals)


def spread(items: Sequence[T], cap: int) -> list[T]:
    """At most ``cap`` items evenly spread over ``items`` (all of them when cap is 0 or enough)."""
    n = len(items)
    if cap <= 0 or n <= cap:
        return list(items)
    return [items[((2 * i + 1) * n) // (2 * cap)] for i in range(cap)]


def _others(events: list[LaneChange], track_id: int, first: int, last: int,
            own: LaneChange | None) -> tuple[tuple[int, int, int, int, int, int], ...]:
    """Events of ``track_id`` other than ``own`` whose [f0, ff] span overlaps first..last."""
    out = []
    for e in events:
        if e.id_d != track_id or e is own:
            continue
        lo, hi = min(e.f0, e.fe, e.ff), max(e.f0, e.fe, e.ff)
        if lo <= last and first <= hi:
            out.append((e.type, e.f0, e.fe, e.ff, e.blinker, e.line))
    return tuple(sorted(out, key=lambda o: (o[5], o[2])))


def _window(drive: Drive, track: Track, cut: Cut, key: str, label: int, tte: int, first: int,
            last: int, split: str, ev: LaneChange | None, jitter: int,
            others: tuple = ()) -> Window:
    return Window(
        key=key,
        drive=drive.name,
        track_id=track.track_id,
        category=int(track.category),
        label=label,
        tte=tte,
        first=first,
        last=last,
        boxes=cut.boxes,  # type: ignore[arg-type]
        interpolated=cut.interpolated,
        split=split,
        event_type=None if ev is None else ev.type,
        event_f0=None if ev is None else ev.f0,
        event_fe=None if ev is None else ev.fe,
        event_ff=None if ev is None else ev.ff,
        blinker=None if ev is None else ev.blinker,
        jitter=jitter,
        other_events=others,
    )


def _positives(drive: Drive, config: BuildConfig, events: list[LaneChange], tte: int, split_of):
    windows: list[Window] = []
    skipped: list[Skipped] = []
    rec, drv = drive.files.record, drive.files.drive
    for ev in events:
        if ev.odd:
            # Kept, counted and named, never a positive (the toolkit reads it as "unknown").
            last = ev.fe - tte
            skipped.append(Skipped(sample_key(rec, drv, ev.id_d, ev.fe, last), drive.name, ev.id_d,
                                   POSITIVE_TYPES.get(ev.type, NLC), tte, last, "odd-event-row",
                                   f"lane_changes.txt line {ev.line}: {ev.odd}"))
            continue
        if ev.type not in config.event_types:
            continue
        label = POSITIVE_TYPES[ev.type]
        for j in range(config.jitter + 1):
            last = ev.fe - tte - j
            first = last - config.horizon + 1
            key = sample_key(rec, drv, ev.id_d, ev.fe, last)
            track = drive.tracks.get(ev.id_d)
            if track is None:
                cut = Cut(None, (), "event-track-missing",
                          f"event at frame {ev.fe} (line {ev.line}): no track {ev.id_d}")
            elif track.category not in config.categories:
                cut = Cut(None, (), "category-excluded", f"track {ev.id_d} has category {track.category}")
            else:
                cut = _check(drive, track, first, last, config.max_gap)
            if cut.boxes is None:
                skipped.append(Skipped(key, drive.name, ev.id_d, label, tte, last, cut.reason, cut.detail))
                continue
            others = _others(events, ev.id_d, first, last, ev)
            if others and config.positives_with_other_events == "skip":
                shown = ", ".join(f"type {o[0]} fe {o[2]} (line {o[5]})" for o in others)
                skipped.append(Skipped(key, drive.name, ev.id_d, label, tte, last,
                                       "other-event-in-window", f"frames {first}..{last} also hold {shown}"))
                continue
            windows.append(
                _window(drive, track, cut, key, label, tte, first, last, split_of(ev.id_d), ev, j, others)
            )
    return windows, skipped


def _negatives(drive: Drive, config: BuildConfig, busy, tte: int, split_of):
    windows: list[Window] = []
    skipped: list[Skipped] = []
    rec, drv = drive.files.record, drive.files.drive
    h = config.horizon
    for tid in sorted(drive.tracks):
        track = drive.tracks[tid]
        if track.category not in config.categories or len(track) == 0:
            continue
        mine = busy.get(tid, [])
        valid: list[Window] = []
        failed: list[Skipped] = []
        for last in range(track.first + h - 1, track.last + 1, config.nlc_stride):
            first = last - h + 1
            if _overlaps(mine, first, last + tte):
                continue  # not a no-lane-change window: not a candidate at all
            key = sample_key(rec, drv, tid, None, last)
            cut = _check(drive, track, first, last, config.max_gap)
            if cut.boxes is None:
                failed.append(Skipped(key, drive.name, tid, NLC, tte, last, cut.reason, cut.detail))
                continue
            valid.append(_window(drive, track, cut, key, NLC, tte, first, last, split_of(tid), None, 0))
        windows.extend(spread(valid, config.nlc_per_track))
        if config.nlc_per_track == 0 or len(valid) < config.nlc_per_track:
            skipped.extend(failed)
    return windows, skipped


def plan_drive(drive: Drive, config: BuildConfig) -> DrivePlan:
    """``{tte: TtePlan(windows, skipped)}`` for one drive; windows and skips sorted by key."""
    config.validate()
    events = _unique_events(drive)
    busy = _busy_intervals(events, config.nlc_margin)

    def split_of(track_id: int) -> str:
        return assign(drive.name, track_id, config.split_by, config.seed, config.val_fraction)

    out: DrivePlan = {}
    for tte in config.ttes:
        pw, ps = _positives(drive, config, events, tte, split_of)
        nw, ns = _negatives(drive, config, busy, tte, split_of)
        windows = sorted(pw + nw, key=lambda w: w.key)
        skipped = sorted(ps + ns, key=lambda s: s.key)
        check_unique_keys([w.key for w in windows] + [s.key for s in skipped], f"{drive.name} TTE {tte}")
        out[tte] = TtePlan(windows, skipped)
    return out


def check_unique_keys(keys: Iterable[str], where: str) -> None:
    """Raise when a key repeats: two windows would overwrite each other in a shard."""
    seen: set[str] = set()
    dup = sorted({k for k in keys if k in seen or seen.add(k)})  # type: ignore[func-returns-value]
    if dup:
        shown = ", ".join(dup[:5]) + (f" and {len(dup) - 5} more" if len(dup) > 5 else "")
        raise LcprepError(f"{where}: sample keys collide: {shown}")


# ----------------------------------------------------------------------------------- summary


@dataclass
class Plan:
    """What a build will write: per TTE, windows per split and class, and skips per reason.

    Windows do not depend on the ROI scale, so every scale of a TTE has the same counts.
    """

    scales: tuple[int, ...]
    ttes: tuple[int, ...]
    horizon: int
    drives: tuple[str, ...]
    windows: dict[int, dict[str, dict[str, int]]] = field(default_factory=dict)  # tte/split/class
    skipped: dict[int, dict[str, int]] = field(default_factory=dict)  # tte/reason

    def total(self, tte: int) -> int:
        return sum(sum(c.values()) for c in self.windows[tte].values())

    def records(self) -> list[dict]:
        """One manifest-like record per (scale, TTE) dataset, for ``lcprep.datasets.stats.format_table``."""
        out = []
        for scale in self.scales:
            for tte in self.ttes:
                splits = {
                    s: {"samples": sum(c.values()), "classes": dict(c)} for s, c in self.windows[tte].items()
                }
                out.append(
                    {
                        "dataset": f"roi-x{scale}/tte-{tte}",
                        "roi_scale": scale,
                        "tte": tte,
                        "splits": splits,
                        "skipped": dict(self.skipped[tte]),
                        "total_samples": self.total(tte),
                    }
                )
        return out


def summarise(plans: Mapping[str, DrivePlan], config: BuildConfig) -> Plan:
    """Counts of a whole build's plans (drive name -> drive plan)."""
    plan = Plan(tuple(config.scales), tuple(config.ttes), config.horizon, tuple(sorted(plans)))
    for tte in config.ttes:
        counts = {s: {name: 0 for name in CLASS_NAMES} for s in ("train", "val")}
        reasons: dict[str, int] = {}
        for dp in plans.values():
            for w in dp[tte].windows:
                counts[w.split][CLASS_NAMES[w.label]] += 1
            for s in dp[tte].skipped:
                reasons[s.reason] = reasons.get(s.reason, 0) + 1
        plan.windows[tte] = counts
        plan.skipped[tte] = dict(sorted(reasons.items()))
    return plan


def plan_drives(drives: Iterable[Drive], config: BuildConfig) -> tuple[dict[str, DrivePlan], Plan]:
    """Plan every drive of a build; drive names must be unique (keys are built from them)."""
    plans: dict[str, DrivePlan] = {}
    for drive in drives:
        if drive.name in plans:
            raise ConfigError(f"drive {drive.name} is given twice ({drive.files.drive_dir})")
        plans[drive.name] = plan_drive(drive, config)
    return plans, summarise(plans, config)


# ------------------------------------------------------------------------------- sweep (predict)


def sweep_drive(drive: Drive, config: BuildConfig, horizon: int, stride: int = 1) -> list[Window]:
    """Every window an online predictor sees: for each track of a kept category, each label frame
    ``last`` on the stride (``last % stride == 0``) where ``horizon`` frames of the vehicle ending
    there can be cut exactly as a build cuts them (same gap filling, same video bounds).

    Windows carry no label (``label`` 0, ``tte`` 0, split ``"predict"``): prediction needs the
    pixels, not the answer. Sorted by (first frame, track), the order the extractor wants.
    """
    if horizon < 2:
        raise ConfigError(f"horizon must be >= 2 (flow needs two frames), got {horizon}")
    if stride < 1:
        raise ConfigError(f"stride must be >= 1, got {stride}")
    rec, drv = drive.files.record, drive.files.drive
    out: list[Window] = []
    for tid in sorted(drive.tracks):
        track = drive.tracks[tid]
        if track.category not in config.categories or len(track) == 0:
            continue
        start = track.first + horizon - 1
        start += (-start) % stride  # the first frame on the stride
        for last in range(start, track.last + 1, stride):
            first = last - horizon + 1
            cut = _check(drive, track, first, last, config.max_gap)
            if cut.boxes is None:
                continue
            key = sample_key(rec, drv, tid, None, last)
            out.append(_window(drive, track, cut, key, NLC, 0, first, last, "predict", None, 0))
    out.sort(key=lambda w: (w.first, w.track_id))
    return out
