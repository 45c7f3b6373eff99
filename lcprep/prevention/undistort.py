"""Lens undistortion of camera-1 frames, and the per-drive choice of whether to apply it.

The official toolkit undistorts every raw frame (``initUndistortRectifyMap(K, d, I, K)``, float
maps, cubic ``remap``) before it draws the labels, so contours live in undistorted pixels. Whether
the web release's mp4 is already undistorted is documented nowhere, so ``auto`` decides per drive
from the data: labelled contours lie on image edges, and they line up better with the edges of the
frame that is in the labels' geometry. A sample of frames is scored as decoded and as undistorted,
and the better wins; when the two cannot be told apart the choice is said to be undecided.

Evidence is gathered before giving up (issue 22): when the first sample holds too few telling
contour points or the scores are too close, more frames are scored (``SAMPLE_FRAMES`` more, then
twice as many, ...; the whole drive if need be, up to ``MAX_SCORED_FRAMES``). A drive still
undecided then takes the pooled evidence of its record (``pool_by_record``): the drives of one
record with the same intrinsics share the camera and, presumably, the processing. A raw video is
the sensor's image, distorted by definition: it is always undistorted, and a score that says
otherwise only raises a warning that the calibration may be wrong.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any

import cv2
import numpy as np

from lcprep.errors import ConfigError, VideoError
from lcprep.prevention.model import Drive, Intrinsics
from lcprep.prevention.plumb import PlumbEvidence, plumb_evidence

UNDISTORT_MODES = ("auto", "on", "off")
SAMPLE_FRAMES = 16  # frames scored per drive by ``auto``
# Only contour points that the lens moves by at least this much (px) tell the two apart; near the
# principal point both geometries coincide and those points would only dilute the score.
MIN_SHIFT = 3.0
MIN_POINTS = 60  # such points in the sample below which ``auto`` cannot tell
# While undecided, more frames are scored until this many telling points are in (or the drive, or
# MAX_SCORED_FRAMES, runs out): with 4x MIN_POINTS the scores are as close as they will get.
ENOUGH_POINTS = 4 * MIN_POINTS
MAX_SCORED_FRAMES = 256  # bounds auto's cost on a long drive (about 0.1 s a frame at 1920x600)
# Relative score difference below which the two are taken as indistinguishable. Measured on
# synthetic drives (benchmarks/bench_undistort.py, tests): the right geometry wins by 16-50 %.
MARGIN = 0.10
# The plumb-line evidence (plumb.py) of a drive the contours leave undecided: PLUMB_FRAMES frames
# spread over it; decided when at least PLUMB_SEGMENTS segments voted, the score is at least
# PLUMB_MARGIN from 0 and PLUMB_Z standard errors (bench_undistort_auto.py).
PLUMB_LINES = True  # the plumb-line step at all (tests of the contours' own rules turn it off)
PLUMB_FRAMES = 16
PLUMB_SEGMENTS = 30
PLUMB_MARGIN = 0.2
PLUMB_Z = 4.0


@dataclass(frozen=True)
class UndistortDecision:
    """What a build (or ``lcprep info``) does with a drive's frames, and why.

    ``score_decoded`` / ``score_undistorted``: mean edge strength under the labelled contour points
    (relative to the frame's mean edge strength) on the ``frames`` sampled, as decoded and after
    undistortion; None when not scored.
    """

    mode: str  # requested: auto, on, off
    apply: bool  # frames are undistorted before cropping
    decided: bool  # False: auto could not tell the two apart (reason says why)
    reason: str
    score_decoded: float | None = None
    score_undistorted: float | None = None
    frames: tuple[int, ...] = ()
    points: int = 0
    # Decided by the pooled evidence of these drives of its record (pool_by_record); recorded
    # only when so (a drive decided alone has the record it always had).
    record_drives: tuple[str, ...] = ()
    # The plumb-line evidence (plumb.py), only for a drive whose contours could not tell: its
    # score (+: through the lens), standard error and voting segments.
    plumb: PlumbEvidence | None = None
    # The remap's kernel (BuildConfig.undistort_interp) of a drive a build undistorts; recorded
    # only then. Builds made before it was recorded remapped with LEGACY_UNDISTORT_INTERP.
    kernel: str | None = None

    def to_dict(self) -> dict:
        d = asdict(self)
        if self.kernel is None:
            del d["kernel"]
        d["frames"] = list(self.frames)
        if self.record_drives:
            d["record_drives"] = list(self.record_drives)
        else:
            del d["record_drives"]
        if self.plumb is None:
            del d["plumb"]
        else:
            p = self.plumb
            d["plumb"] = {"score": round(p.score, 6), "se": round(p.se, 6) if np.isfinite(p.se) else None,
                          "segments": p.segments, "frames": p.frames}
        return d

    @property
    def by_record(self) -> bool:
        return bool(self.record_drives)


def has_distortion(intrinsics: Intrinsics | None) -> bool:
    return intrinsics is not None and bool(np.any(intrinsics.dist_coeffs != 0.0))


@functools.lru_cache(maxsize=4)
def _maps(intrinsics: Intrinsics, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    # Cached per process: a drive's chunks share one pair of maps (about 7 MB at 1920x600).
    k = intrinsics.camera_matrix
    # The toolkit's call: new camera matrix = K, no rectification, float maps ...
    mx, my = cv2.initUndistortRectifyMap(k, intrinsics.dist_coeffs, None, k, (width, height), cv2.CV_32FC1)
    # ... in the fixed-point form that OpenCV 3.4-4.x's remap converts float maps to before it
    # interpolates (there: the same bytes as the toolkit's float maps). OpenCV 5 rewrote remap's
    # float-map path, not its fixed-point one: with these maps bilinear gives the same bytes on
    # 4.x and 5.x, and cubic differs by 1 on about 0.1 % of values instead of 2-4 % (REMAP_CHANGED_MAJOR).
    return cv2.convertMaps(mx, my, cv2.CV_16SC2)


def undistorter(intrinsics: Intrinsics, width: int, height: int) -> Callable[[np.ndarray], np.ndarray]:
    """A function frame -> undistorted frame, as the toolkit does it (cubic remap, border 0)."""
    map1, map2 = _maps(intrinsics, int(width), int(height))
    return lambda img: cv2.remap(img, map1, map2, cv2.INTER_CUBIC)


def drive_undistorter(drive: Drive) -> Callable[[np.ndarray], np.ndarray]:
    if drive.intrinsics is None:
        raise ConfigError(f"{drive.name}: undistortion needs camera1_intrinsic_calibration.dat")
    return undistorter(drive.intrinsics, drive.width, drive.height)


Rect = tuple[int, int, int, int]  # x0, y0, x1, y1: half-open pixel bounds inside the image
RegionUndistorter = Callable[[np.ndarray, Sequence[Rect]], np.ndarray]

# Above this share of the frame covered by the regions, one remap of the whole frame is done
# instead of one per region: measured by benchmarks/bench_undistort.py --crossover (the regions'
# remaps cost what their pixels cost, plus a call and a copy each).
FULL_FRAME_SHARE = 0.95


def disjoint_rects(rects: Sequence[Rect]) -> list[Rect]:
    """The union of ``rects`` as disjoint rectangles: horizontal bands between the rectangles' top
    and bottom edges, each band's merged column runs, and runs of bands with the same columns
    joined again (deterministic; no pixel is remapped twice)."""
    rs = [r for r in rects if r[2] > r[0] and r[3] > r[1]]
    ys = sorted({v for r in rs for v in (r[1], r[3])})
    out: list[Rect] = []
    open_runs: dict[tuple[int, int], int] = {}  # (x0, x1) -> index in out of the band it extends
    for top, bottom in zip(ys[:-1], ys[1:], strict=False):
        spans = sorted((r[0], r[2]) for r in rs if r[1] <= top and r[3] >= bottom)
        runs: list[tuple[int, int]] = []
        for x0, x1 in spans:
            if runs and x0 <= runs[-1][1]:
                runs[-1] = (runs[-1][0], max(runs[-1][1], x1))
            else:
                runs.append((x0, x1))
        nxt: dict[tuple[int, int], int] = {}
        for run in runs:
            i = open_runs.get(run)
            if i is not None and out[i][3] == top:
                out[i] = (run[0], out[i][1], run[1], bottom)
            else:
                i = len(out)
                out.append((run[0], top, run[1], bottom))
            nxt[run] = i
        open_runs = nxt
    return out


# The remap's kernel per BuildConfig.undistort_interp (lcprep.config.UNDISTORT_INTERPS).
INTERPOLATIONS = {"linear": cv2.INTER_LINEAR, "cubic": cv2.INTER_CUBIC}


def region_undistorter(intrinsics: Intrinsics, width: int, height: int, interp: str = "linear") -> RegionUndistorter:
    """A function (frame, regions) -> a frame that equals the undistorted frame byte for byte on
    every pixel of the regions, and is 0 elsewhere: with ``interp="linear"`` (the build's default)
    the maps under a bilinear kernel (the same bytes on every OpenCV; crops 48-60 dB from the
    cubic ones, docs/performance.md); with ``"cubic"``, the toolkit's (the ``undistorter``'s).

    Each output pixel of ``remap`` depends only on its own map entries and the whole source frame,
    so the same call on a window of the maps gives that window of the full remap, bytes included
    (tested at every border, with the kernel's reach outside the image). When the regions cover
    more than ``FULL_FRAME_SHARE`` of the frame, the whole frame is remapped at once."""
    w, h = int(width), int(height)
    map1, map2 = _maps(intrinsics, w, h)
    kernel = INTERPOLATIONS[interp]

    def fix(img: np.ndarray, regions: Sequence[Rect]) -> np.ndarray:
        rects = disjoint_rects(regions)
        if sum((r[2] - r[0]) * (r[3] - r[1]) for r in rects) > FULL_FRAME_SHARE * w * h:
            return cv2.remap(img, map1, map2, kernel)
        out = np.zeros(img.shape, dtype=img.dtype)
        for x0, y0, x1, y1 in rects:
            out[y0:y1, x0:x1] = cv2.remap(img, map1[y0:y1, x0:x1], map2[y0:y1, x0:x1], kernel)
        return out

    return fix


# OpenCV 5.0 changed ``remap``. With float maps (lcprep before its maps were fixed-point) cubic and
# linear alike: 3.4-4.x (the toolkit's, byte-identical to one another) and 5.x differ by up to 1-3
# grey levels on some pixels (about 62-65 dB on a frame). With the fixed-point maps of ``_maps``:
# linear not at all, cubic by 1 on about 0.1 % of values (benchmarks/bench_undistort.py --opencv). Only
# undistorted frames depend on it; every other byte of a build is the same under both
# (tests/project/test_byte_pin.py). Measured and chosen in issue 22.
REMAP_CHANGED_MAJOR = 5


def remap_family(opencv_version: str) -> str:
    """Which remap an OpenCV version computes: "3.4-4.x" (the toolkit's) or "5.x" (for the
    kernels and maps whose pixels changed in 5.0: cubic, and float maps)."""
    try:
        major = int(str(opencv_version).split(".")[0])
    except ValueError:
        return "unknown"
    return "5.x" if major >= REMAP_CHANGED_MAJOR else "3.4-4.x"


def drive_region_undistorter(drive: Drive, interp: str = "linear") -> RegionUndistorter:
    if drive.intrinsics is None:
        raise ConfigError(f"{drive.name}: undistortion needs camera1_intrinsic_calibration.dat")
    return region_undistorter(drive.intrinsics, drive.width, drive.height, interp)


def edge_map(frame: np.ndarray) -> np.ndarray:
    """Edge strength per pixel, relative to the frame's mean: grey, light blur, Sobel magnitude,
    then the maximum over each 3x3 neighbourhood (contour points are a pixel or two off)."""
    grey = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.ndim == 3 else frame
    grey = cv2.GaussianBlur(grey.astype(np.float32), (0, 0), 1.0)
    gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3)
    mag = cv2.magnitude(gx, gy)
    mag = cv2.dilate(mag, np.ones((3, 3), np.uint8))
    return mag / max(float(mag.mean()), 1e-6)


def contour_score(edges: np.ndarray, points: np.ndarray) -> tuple[float, int]:
    """(sum of edge strength at the points inside the image, number of such points)."""
    h, w = edges.shape
    p = np.asarray(points, dtype=np.int64).reshape(-1, 2)
    inside = (p[:, 0] >= 0) & (p[:, 0] < w) & (p[:, 1] >= 0) & (p[:, 1] < h)
    p = p[inside]
    return float(edges[p[:, 1], p[:, 0]].sum(dtype=np.float64)), int(p.shape[0])


def distort_points(intrinsics: Intrinsics, points: np.ndarray) -> np.ndarray:
    """Where the lens puts ideal pixels (N, 2): OpenCV's forward model, the one that
    ``initUndistortRectifyMap`` evaluates."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    i = intrinsics
    y = (p[:, 1] - i.cy) / i.fy
    x = (p[:, 0] - i.cx - i.sk * y) / i.fx
    r2 = x * x + y * y
    radial = 1.0 + r2 * (i.k1 + r2 * (i.k2 + r2 * i.k3))
    xd = x * radial + 2.0 * i.p1 * x * y + i.p2 * (r2 + 2.0 * x * x)
    yd = y * radial + i.p1 * (r2 + 2.0 * y * y) + 2.0 * i.p2 * x * y
    return np.column_stack([i.cx + i.fx * xd + i.sk * yd, i.cy + i.fy * yd])


def telling_points(intrinsics: Intrinsics | None, points: np.ndarray) -> np.ndarray:
    """The contour points the lens moves by at least MIN_SHIFT pixels (all without intrinsics)."""
    p = np.asarray(points).reshape(-1, 2)
    if intrinsics is None:
        return p
    shift = np.hypot(*(distort_points(intrinsics, p) - p).T)
    return p[shift >= MIN_SHIFT]


def _frame_points(drive: Drive) -> dict[int, list[np.ndarray]]:
    """Label frame (inside the video) -> contours of kept tracks on it."""
    out: dict[int, list[np.ndarray]] = {}
    for track in drive.tracks.values():
        for f, c in zip(track.frames.tolist(), track.contours, strict=True):
            v = f + drive.frame_offset
            if len(c) and v >= 0 and (drive.n_frames <= 0 or v < drive.n_frames):
                out.setdefault(f, []).append(c)
    return out


def largest_shift(drive: Drive) -> float:
    """The most the lens moves any contour point of the drive's frames in the video (px; 0 without
    points or intrinsics). Far below MIN_SHIFT (a few tenths of a pixel, under the labels' own
    pixel or two of jitter) the contours cannot tell the two geometries apart at all."""
    if drive.intrinsics is None:
        return 0.0
    most = 0.0
    for contours in _frame_points(drive).values():
        p = np.concatenate(contours).astype(np.float64)
        most = max(most, float(np.hypot(*(distort_points(drive.intrinsics, p) - p).T).max()))
    return most


def sample_frames(drive: Drive, n: int = SAMPLE_FRAMES, exclude: frozenset[int] = frozenset()) -> list[int]:
    """Up to ``n`` label frames spread over the drive (less ``exclude``), each the frame with the
    most telling contour points in its stretch (deterministic); frames without any are never
    picked."""
    count = {f: len(telling_points(drive.intrinsics, np.concatenate(cs)))
             for f, cs in _frame_points(drive).items() if f not in exclude}
    frames = sorted(f for f, c in count.items() if c)
    if not frames:
        return []
    chunks = np.array_split(np.asarray(frames), min(n, len(frames)))
    return [int(max(c.tolist(), key=lambda f: (count[f], -f))) for c in chunks if c.size]


def frame_sums(
    drive: Drive, frames: list[int], read: Callable[[Drive, int], np.ndarray]
) -> dict[int, tuple[float, float, int]]:
    """Per frame of ``frames`` with telling points: (sum of edge strength under them as decoded,
    the same undistorted, their number). Unreadable frames are left out."""
    fix = drive_undistorter(drive)
    points_of = _frame_points(drive)
    out: dict[int, tuple[float, float, int]] = {}
    for f in frames:
        if f not in points_of:
            continue
        pts = telling_points(drive.intrinsics, np.concatenate(points_of[f]))
        if not len(pts):
            continue
        try:
            img = read(drive, f)
        except VideoError:
            continue  # an unreadable frame says nothing either way
        sd, n = contour_score(edge_map(img), pts)
        su, _ = contour_score(edge_map(fix(img)), pts)
        out[f] = (sd, su, n)
    return out


def _means(sums: dict[int, tuple[float, float, int]]) -> tuple[float, float, int]:
    tot_d = sum(v[0] for v in sums.values())
    tot_u = sum(v[1] for v in sums.values())
    n = sum(v[2] for v in sums.values())
    return (tot_d / n, tot_u / n, n) if n else (0.0, 0.0, 0)


def score_drive(
    drive: Drive, frames: list[int], read: Callable[[Drive, int], np.ndarray]
) -> tuple[float, float, int]:
    """(score as decoded, score undistorted, points scored) over ``frames``: the mean relative
    edge strength under the telling contour points."""
    return _means(frame_sums(drive, frames, read))


def verdict(sd: float, su: float, n: int) -> tuple[bool | None, float]:
    """(undistort?, relative difference) of the scores: None when they cannot be told apart
    (fewer than MIN_POINTS points, or within MARGIN)."""
    rel = (su - sd) / max(su, sd, 1e-9)
    if n < MIN_POINTS or abs(rel) < MARGIN:
        return None, rel
    return su > sd, rel


def plumb_frames(drive: Drive, n: int = PLUMB_FRAMES) -> list[int]:
    """Up to ``n`` label frames spread evenly over the video (the plumb-line test needs no contour)."""
    first = max(0, -drive.frame_offset)
    last = drive.n_frames - 1 - drive.frame_offset
    if last < first:
        return []
    return sorted({int(round(f)) for f in np.linspace(first, last, min(n, last - first + 1))})


def plumb_verdict(ev: PlumbEvidence) -> bool | None:
    """Undistort? from the plumb-line evidence; None when it cannot tell."""
    if ev.segments < PLUMB_SEGMENTS or abs(ev.score) < PLUMB_MARGIN or not abs(ev.score) >= PLUMB_Z * ev.se:
        return None
    return ev.score > 0


def gather(drive: Drive, read: Callable[[Drive, int], np.ndarray], sample: int = SAMPLE_FRAMES
           ) -> tuple[float, float, int, tuple[int, ...]]:
    """(score as decoded, score undistorted, points, frames scored): ``sample`` frames first, then,
    while the scores cannot tell and fewer than ENOUGH_POINTS points are in, ``sample`` more
    frames, then twice as many, ... until the drive's frames with telling points (or
    MAX_SCORED_FRAMES) run out."""
    sums: dict[int, tuple[float, float, int]] = {}
    tried: set[int] = set()
    batch = sample
    while True:
        frames = sample_frames(drive, min(batch, MAX_SCORED_FRAMES - len(tried)), frozenset(tried))
        if not frames:
            break
        tried.update(frames)
        sums.update(frame_sums(drive, frames, read))
        sd, su, n = _means(sums)
        if n >= ENOUGH_POINTS or verdict(sd, su, n)[0] is not None or len(tried) >= MAX_SCORED_FRAMES:
            break
        batch = max(sample, len(tried))  # doubles the frames scored each round
    sd, su, n = _means(sums)
    return sd, su, n, tuple(sorted(tried))


def decide(
    drive: Drive,
    mode: str,
    read_frame: Callable[..., np.ndarray],
    *,
    sample: int = SAMPLE_FRAMES,
) -> UndistortDecision:
    """Whether frames of ``drive`` are undistorted, for ``mode`` in auto/on/off.

    ``on`` needs the intrinsics (ConfigError otherwise). ``auto`` without intrinsics or with zero
    coefficients uses the frames as decoded (undistortion would be the identity). A raw video is
    always undistorted (the sensor's image, as the toolkit does); its scores are still computed,
    and when they say "as decoded" the reason says the calibration is suspect (``warning``). For
    an mp4 it gathers evidence (``gather``); when the scores are within ``MARGIN`` of each other
    or too few contour points fall on the frames scored, it says so and uses the frames as
    decoded (``pool_by_record`` may then decide from the drive's record).
    """
    if mode not in UNDISTORT_MODES:
        raise ConfigError(f"undistort must be one of {', '.join(UNDISTORT_MODES)}, not {mode!r}")
    if mode == "off":
        return UndistortDecision(mode, False, True, "off: frames used as decoded")
    if mode == "on":
        if drive.intrinsics is None:
            raise ConfigError(f"{drive.name}: --undistort on needs camera1_intrinsic_calibration.dat")
        return UndistortDecision(mode, True, True, "on: every frame undistorted")
    if drive.intrinsics is None:
        return UndistortDecision(mode, False, False, "no intrinsics file: frames used as decoded")
    if not has_distortion(drive.intrinsics):
        return UndistortDecision(
            mode, False, False, "distortion coefficients are all 0: frames used as decoded"
        )
    # read_frame is passed in (lcprep.prevention.decide_undistort passes video.read_frame): the
    # video module applies the maps made here, so this module must not import it back.
    raw = drive.files.video_kind == "raw"
    if raw:
        frames = sample_frames(drive, sample)  # the score only checks the calibration here
        sd, su, n = score_drive(drive, frames, read_frame) if frames else (0.0, 0.0, 0)
    else:
        sd, su, n, scored = gather(drive, read_frame, sample)
        frames = list(scored)
    scores = dict(score_decoded=round(sd, 6), score_undistorted=round(su, 6), frames=tuple(frames), points=n)
    undistort, rel = verdict(sd, su, n)
    if raw:
        # The toolkit undistorts every raw frame: a raw file is the sensor's image.
        if undistort is False:
            return UndistortDecision(
                mode, True, True, "raw video: undistorted, as the toolkit does; but the contours fit the frames "
                f"as decoded better (+{-rel:.1%}): the calibration may be wrong", **scores)
        told = (f"contours fit the undistorted frames better, +{rel:.1%}" if undistort
                else "the scores cannot tell the two apart")
        return UndistortDecision(mode, True, True, f"raw video: undistorted, as the toolkit does ({told})", **scores)
    if undistort is None:
        why = (f"{n} contour points the lens moves by >= {MIN_SHIFT:g} px on {len(frames)} scored frames "
               f"(< {MIN_POINTS}; the most it moves any: {largest_shift(drive):.2f} px)") if n < MIN_POINTS \
            else f"scores within {abs(rel):.1%} (< {MARGIN:.0%})"
        if not PLUMB_LINES:
            return UndistortDecision(mode, False, False, f"cannot tell: {why}; frames used as decoded", **scores)
        ev = plumb_evidence(drive, plumb_frames(drive), read_frame, drive_undistorter(drive), distort_points)
        told = plumb_verdict(ev)
        se = f"{ev.se:.2f}" if np.isfinite(ev.se) else "-"
        plumb = f"plumb-line score {ev.score:+.2f} (se {se}) over {ev.segments} segments on {ev.frames} frames"
        if told is not None:
            how = "undistorted frames" if told else "frames as decoded"
            return UndistortDecision(
                mode, told, True, f"the scene's edges are straighter in the {how} ({plumb}); the contours "
                f"alone could not tell: {why}", **scores, plumb=ev)
        return UndistortDecision(mode, False, False, f"cannot tell: {why}; {plumb}; frames used as decoded",
                                 **scores, plumb=ev)
    if undistort:
        return UndistortDecision(
            mode, True, True, f"contours fit the undistorted frames better (+{rel:.1%})", **scores)
    return UndistortDecision(
        mode, False, True, f"contours fit the frames as decoded better (+{-rel:.1%}): already undistorted",
        **scores)


def calibration_warning(drive: Drive, d: UndistortDecision) -> str | None:
    """One line when a raw drive's scores disagree with undistorting it (the calibration file and
    the scores), else None."""
    if drive.files.video_kind != "raw" or d.mode != "auto" or d.score_decoded is None or not d.apply:
        return None
    if verdict(d.score_decoded, d.score_undistorted or 0.0, d.points)[0] is not False:
        return None
    calib = drive.files.intrinsics or "the intrinsics file"
    return (f"{drive.name}: raw video undistorted with {calib}, but its contours fit the frames as decoded "
            f"better (edge score as decoded {d.score_decoded:.3f}, undistorted {d.score_undistorted:.3f}, "
            f"{d.points} points): check the calibration")


def record_key(drive: Drive) -> tuple[int, Intrinsics] | None:
    """The pool an mp4 drive's ``auto`` evidence may join (its record and intrinsics: the same
    camera); None for a raw drive (always undistorted) or one without intrinsics."""
    if drive.files.video_kind == "raw" or drive.intrinsics is None:
        return None
    return (int(drive.files.record), drive.intrinsics)


def pool_by_record(members: Sequence[tuple[str, Any, UndistortDecision]]) -> list[UndistortDecision]:
    """``(drive name, record_key, decision)`` of each drive -> the decisions, with every undecided
    ``auto`` drive decided, where the pooled evidence can tell, by its record: the drives of the same
    key, their telling contour points summed (score x points), and where those cannot tell, their
    plumb-line evidence (``pooled_plumb``). Drives of the record that decided alone keep their
    decision; pooling is refused when they disagree (their processing differs). A pooled decision
    names the drives pooled (``record_drives``)."""
    groups: dict[Any, list[int]] = {}
    for i, (_, key, d) in enumerate(members):
        if key is not None and d.mode == "auto" and d.score_decoded is not None:
            groups.setdefault(key, []).append(i)
    out = [d for _, _, d in members]
    for idx in groups.values():
        ds = [members[i][2] for i in idx]
        if len(idx) < 2 or all(d.decided for d in ds):
            continue
        alone = {d.apply for d in ds if d.decided}
        n = sum(d.points for d in ds)
        tot_d = sum((d.score_decoded or 0.0) * d.points for d in ds)
        tot_u = sum((d.score_undistorted or 0.0) * d.points for d in ds)
        names = tuple(sorted(members[i][0] for i in idx))
        undistort, rel = verdict(tot_d / n, tot_u / n, n) if n else (None, 0.0)
        with_lines = [i for i in idx if members[i][2].plumb is not None]
        lines = pooled_plumb([members[i][2].plumb for i in with_lines]) if len(with_lines) > 1 else None
        by_lines = plumb_verdict(lines) if lines is not None else None
        for i in idx:
            d = members[i][2]
            if d.decided:
                continue
            if len(alone) > 1:
                out[i] = replace(d, reason=d.reason + f"; its record's drives ({', '.join(names)}) that decided alone "
                                 "disagree, so their evidence is not pooled")
            elif undistort is not None and alone <= {undistort}:
                how = "undistorted frames" if undistort else "frames as decoded"
                out[i] = replace(d, apply=undistort, decided=True, record_drives=names,
                                 reason=f"decided by its record: the {n} contour points of {', '.join(names)} fit the "
                                        f"{how} better (+{abs(rel):.1%}; this drive alone: "
                                        f"{d.reason.removesuffix('; frames used as decoded')})")
            elif undistort is None and by_lines is not None and alone <= {by_lines}:
                how = "undistorted frames" if by_lines else "frames as decoded"
                pooled = tuple(sorted(members[j][0] for j in with_lines))
                out[i] = replace(d, apply=by_lines, decided=True, record_drives=pooled,
                                 reason=f"decided by its record: the scene's edges of {', '.join(pooled)} are "
                                        f"straighter in the {how} (plumb-line score {lines.score:+.2f} "
                                        f"(se {lines.se:.2f}) over {lines.segments} segments; this drive alone: "
                                        f"{d.reason.removesuffix('; frames used as decoded')})")
    return out


def pooled_plumb(evidence: Sequence[PlumbEvidence]) -> PlumbEvidence | None:
    """The plumb-line evidence of several drives of one camera as one: their scores' mean weighted
    by segments, its standard error from theirs (independent drives); None without any with a
    standard error (fewer than 3 frames that voted)."""
    evs = [e for e in evidence if e.segments and np.isfinite(e.se)]
    if not evs:
        return None
    w = np.array([e.segments for e in evs], dtype=np.float64)
    score = float(np.sum(w * np.array([e.score for e in evs])) / w.sum())
    se = float(np.sqrt(np.sum((w * np.array([e.se for e in evs])) ** 2)) / w.sum())
    return PlumbEvidence(score, se, int(sum(e.segments for e in evs)), int(sum(e.frames for e in evs)))


def format_decision(d: dict) -> str:
    """One line for ``lcprep info`` and the build summary, from ``UndistortDecision.to_dict()``:
    what was done to the frames and why, as information (the scores are in build.json)."""
    applied = "undistorted" if d["apply"] else "used as decoded"
    reason = d["reason"].removesuffix(": frames used as decoded")
    if d["mode"] in ("on", "off"):
        return f"frames {applied} (--undistort {d['mode']})"
    if reason.startswith("cannot tell: "):
        # An undecided auto is the normal case on footage with few vehicles near the image's edges.
        detail = reason.removeprefix("cannot tell: ").replace("; frames used as decoded", "")
        return f"frames {applied}, the default ({d['mode']}: the contours alone do not settle it: {detail})"
    return f"frames {applied} ({d['mode']}: {reason})"
