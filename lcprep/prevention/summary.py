"""A drive's facts as plain data: what `lcprep info` prints and what --json writes."""

from __future__ import annotations

from collections import Counter

from lcprep.prevention.model import CATEGORY_NAMES, EVENT_TYPES, Drive
from lcprep.prevention.undistort import UndistortDecision, format_decision


def _category(code: int) -> str:
    return CATEGORY_NAMES.get(code, f"category-{code}")


def summarize(drive: Drive, undistort: UndistortDecision | None = None) -> dict:
    """JSON-ready summary with a fixed structure (all event types present, zero or not);
    ``undistort`` (when the video was probed) is the frames' undistortion decision."""
    files = drive.files
    by_cat = Counter(_category(t.category) for t in drive.tracks.values())
    by_type = Counter(e.type for e in drive.events)
    duration = drive.n_frames / drive.fps if drive.fps else 0.0
    return {
        "name": drive.name,
        "record": files.record,
        "drive": files.drive,
        "path": str(files.drive_dir),
        "layout": files.layout,
        "video": {
            "path": str(files.video) if files.video else None,
            "kind": files.video_kind,
            "frames": drive.n_frames,
            "frames_exact": drive.n_frames_exact,
            "fps": round(float(drive.fps), 6),
            "duration_s": round(duration, 3),
            "width": drive.width,
            "height": drive.height,
            "partial_frame_bytes": drive.partial_frame_bytes,
        },
        "frame_offset": drive.frame_offset,
        "negative_ids": drive.negative_ids,
        "ids": {"negative_rows": drive.negative_id_rows, "zero_rows": drive.zero_id_rows},
        "tracks": len(drive.tracks),
        "tracks_by_category": dict(sorted(by_cat.items())),
        "detections": drive.n_detections,
        "track_detections": int(sum(len(t) for t in drive.tracks.values())),
        "events": {
            "total": len(drive.events),
            "by_type": {
                **{name: by_type.get(code, 0) for code, name in EVENT_TYPES.items()},
                "unknown": sum(n for code, n in by_type.items() if code not in EVENT_TYPES),
            },
            "blinker": sum(1 for e in drive.events if e.blinker == 1),
            "odd_rows": sum(1 for e in drive.events if e.odd),
            "skipped_rows": drive.skipped_events,
        },
        "manual_labels": None if drive.labels is None else len(drive.labels),
        "camera_log_entries": None if drive.camera_log is None else len(drive.camera_log),
        "intrinsics": None if files.intrinsics is None else str(files.intrinsics),
        "problems": [
            {"level": p.level, "code": p.code, "count": p.count, "message": p.message}
            for p in drive.problems
        ],
        "undistort": None if undistort is None else undistort.to_dict(),
        "errors": sum(p.count for p in drive.problems if p.level == "error"),
        "warnings": sum(p.count for p in drive.problems if p.level == "warning"),
    }


def format_summary(s: dict) -> str:
    """Human-readable block for one drive."""
    v, ev = s["video"], s["events"]
    count_kind = "exact" if v["frames_exact"] else "container count"
    if v["kind"] is None or (v["frames"] == 0 and not v["frames_exact"]):
        video = f"{v['path']}: not probed; {v['width']}x{v['height']} assumed"
    else:
        video = (
            f"{v['path']} ({v['kind']}): {v['frames']} frames ({count_kind}), "
            f"{v['duration_s']:.1f} s at {v['fps']:g} fps, {v['width']}x{v['height']}"
        )
    cats = ", ".join(f"{k} {n}" for k, n in s["tracks_by_category"].items()) or "none"
    types = ", ".join(f"{k} {n}" for k, n in ev["by_type"].items() if n) or "none"
    lines = [
        f"{s['name']}  {s['path']}  ({s['layout']} layout)",
        f"  video       {video}",
        f"  offset      video frame = label frame {s['frame_offset']:+d}",
        f"  tracks      {s['tracks']} ({cats})",
        f"  detections  {s['track_detections']} in tracks, {s['detections']} rows read "
        f"(negative ids: {s['negative_ids']})",
        f"  ids <= 0    {s['ids']['negative_rows']} rows with a negative id, "
        f"{s['ids']['zero_rows']} with id 0 (never a track)",
        f"  events      {ev['total']}: {types}",
        f"  odd rows    {ev['odd_rows']} events with a type outside 1..6 or a blinker outside "
        "{0, 1} (kept, never positive)",
        f"  blinker     {ev['blinker']}/{ev['total']} events",
        f"  skipped     {ev['skipped_rows']} lane_changes rows with f0 = -1",
    ]
    if v.get("partial_frame_bytes"):
        lines.append(f"  partial     {v['partial_frame_bytes']} bytes of a cut-off last frame ignored")
    und = s.get("undistort")
    if und is not None:
        lines.append(f"  undistort   {format_decision(und)}")
    if s["manual_labels"] is not None:
        lines.append(f"  labels      {s['manual_labels']} manual boxes")
    if s["camera_log_entries"] is not None:
        lines.append(f"  camera log  {s['camera_log_entries']} entries")
    if not s["problems"]:
        lines.append("  problems    none")
    else:
        lines.append(f"  problems    {s['errors']} errors, {s['warnings']} warnings")
        lines += [
            f"    {p['level']:<8}{p['code']} ({p['count']}): {p['message']}" for p in s["problems"]
        ]
    return "\n".join(lines)
