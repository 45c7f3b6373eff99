"""Pure planning of one synthetic drive from a seed: traffic, lane changes, blinkers. No pixels.

Traffic is simulated from a pre-roll before frame 0 so that the drive opens on steady traffic.
Each lane has its own speed relative to the ego (left lanes faster than right ones); a vehicle
drives at its lane's speed and adapts to the new lane's during a lane change. Faster vehicles
enter from behind (from the sides of the picture), slower ones appear far ahead. Plans are
accepted only when they keep SAFE_GAP to every vehicle sharing a lane (both lanes while the body
overlaps two) and nothing sits closer than EGO_GAP in the ego lane, so the picture never shows
two cars through each other.

A lane change runs from ``f0`` to ``ff`` with a smooth lateral profile that puts the middle of the
rear bumper exactly over the marking at ``fe`` (the dataset's definition of the event frame).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lcprep.prevention.model import LLC_TYPE, RLC_TYPE
from lcprep.synth.geometry import BodyShape, Camera, Road, box_corners, projected_bbox

LEFT, RIGHT = -1, 1


@dataclass(frozen=True)
class SynthConfig:
    """Everything that shapes a synthetic drive besides its seed."""

    frames: int = 400
    fps: float = 10.0
    vehicles: float = 8.0  # mean vehicles within detection range, all lanes (traffic density)
    lc_rate: float = 12.0  # wanted lane changes per vehicle-minute in view (gaps permitting)
    lanes: int = 3
    truck_share: float = 0.2
    blinker_prob: float = 0.85  # events with blinker = 1 (16/18 in the real R4D3 file)
    distractor_prob: float = 0.3  # vehicles that blink once while keeping their lane
    miss_prob: float = 0.02  # per detection: a miss of 1-2 frames starts here
    manual_label_prob: float = 0.5  # event vehicles that also get manual boxes (id_l >= 0)
    preroll: int = 200  # frames of traffic simulated before frame 0
    # Lens distortion in the dataset's order k1 k2 k3 p1 p2: a mild barrel lens of the kind a
    # 1920x600 automotive camera has (shifts of 10-90 px toward the image borders).
    distortion: tuple[float, float, float, float, float] = (-0.14, 0.035, 0.0, 0.0006, -0.0004)
    mp4_distorted: bool = False  # True: the mp4 shows the camera's (distorted) image, like raw
    texture: bool = True  # road, verges and rails textured, moving with the ego
    odd_rows: bool = False  # add label rows outside the documented values (see generate)
    cloud_lead: int = 3  # LiDAR cloud index = camera frame + lead + drive (never equal)

    def validate(self) -> None:
        from lcprep.errors import ConfigError

        if self.frames < 1:
            raise ConfigError(f"frames must be >= 1, got {self.frames}")
        if not 2 <= self.lanes <= 5:
            raise ConfigError(f"lanes must be between 2 and 5, got {self.lanes}")
        if self.vehicles <= 0:
            raise ConfigError(f"vehicles (traffic density) must be > 0, got {self.vehicles}")
        if self.lc_rate < 0:
            raise ConfigError(f"lane-change rate must be >= 0, got {self.lc_rate}")
        if len(self.distortion) != 5:
            raise ConfigError(f"distortion needs 5 coefficients (k1 k2 k3 p1 p2), got {self.distortion}")
        if self.cloud_lead < 1:
            raise ConfigError(f"cloud_lead must be >= 1 (cloud index != frame), got {self.cloud_lead}")
        for name in ("truck_share", "blinker_prob", "distractor_prob", "miss_prob",
                     "manual_label_prob"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ConfigError(f"{name} must be in [0, 1], got {value}")


# Detection and rendering limits (metres of rear-bumper distance).
Z_NEAR = 0.5  # clip plane for drawing vehicles alongside the ego
Z_DETECT_MIN = 4.0
Z_DETECT_MAX = 100.0  # farther vehicles are drawn but not detected (too small for the CNN)
Z_RENDER_MAX = 150.0
Z_BEHIND = -25.0  # vehicles that fall this far behind leave the simulation
EGO_GAP = 12.0  # nothing closer than this in the ego lane
SAFE_GAP = 4.0  # bumper-to-bumper gap kept between vehicles sharing a lane
EDGE_MARGIN = 4  # pixels: a detectable silhouette stays this far inside the image
MIN_HEIGHT_PX = 14.0

HERMITE_MONOTONE = 1.5  # peak slope of the profile relative to (ff - f0): smoothstep's


@dataclass(frozen=True)
class Maneuver:
    f0: int
    fe: int
    ff: int
    from_lane: int
    to_lane: int
    blinker: int

    @property
    def type(self) -> int:
        return LLC_TYPE if self.to_lane < self.from_lane else RLC_TYPE

    @property
    def side(self) -> int:
        return LEFT if self.to_lane < self.from_lane else RIGHT


@dataclass(frozen=True)
class Blink:
    """Turn indicator on ``side`` blinking over frames [start, stop)."""

    start: int
    stop: int
    side: int
    phase: float  # 0..1, where in the on/off cycle it starts
    hz: float = 1.5


@dataclass
class VehiclePlan:
    index: int
    kind: str  # car, van, truck
    category: int  # COCO-style: 3 car, 8 truck
    shape: BodyShape
    color: tuple[int, int, int]  # BGR body colour
    lane: int  # lane at ``first``
    first: int  # first simulated frame (may be negative: pre-roll)
    last: int  # last simulated frame, inclusive
    z_first: float  # rear-bumper distance at ``first``
    lane_speeds: tuple[float, ...]  # m/s relative to the ego per lane, positive = pulling away
    wobble: tuple[float, float, float]  # amplitude (m), period (frames), phase (rad)
    maneuvers: list[Maneuver] = field(default_factory=list)
    blinks: list[Blink] = field(default_factory=list)
    manual_id: int = -1
    _z_cache: tuple | None = field(default=None, repr=False, compare=False)
    _mask_cache: tuple | None = field(default=None, repr=False, compare=False)

    def z(self, frames: np.ndarray, fps: float) -> np.ndarray:
        """Rear-bumper distance per frame (frames within [first, last])."""
        key = (tuple(self.maneuvers), self.first, self.last, fps)
        if self._z_cache is None or self._z_cache[0] != key:
            self._z_cache = (key, self._integrate_z(fps))
        table = self._z_cache[1]
        idx = np.clip(np.asarray(frames) - self.first, 0, len(table) - 1)
        return table[idx]

    def _integrate_z(self, fps: float) -> np.ndarray:
        # A vehicle drives at its lane's speed and adapts to the new lane's speed while it
        # changes lane, so gaps inside a lane stay constant (no car drives through another).
        t = np.arange(self.first, self.last + 1)
        v = self.lane_speeds[self.lane] + _weighted_progress(
            t, self.maneuvers,
            [self.lane_speeds[m.to_lane] - self.lane_speeds[m.from_lane] for m in self.maneuvers])
        return self.z_first + np.concatenate([[0.0], np.cumsum(v[:-1])]) / fps

    def x(self, frames: np.ndarray, road: Road) -> np.ndarray:
        """Lateral position of the vehicle's centre line (= middle of its rear bumper)."""
        t = np.asarray(frames, dtype=np.float64)
        x = float(road.lane_center(self.lane)) + _weighted_progress(
            t, self.maneuvers,
            [float(road.lane_center(m.to_lane) - road.lane_center(m.from_lane))
             for m in self.maneuvers])
        amp, period, phase = self.wobble
        return x + amp * np.sin(2 * np.pi * t / period + phase) * self._wobble_taper(t)

    def _wobble_taper(self, t: np.ndarray) -> np.ndarray:
        # No drift inside a manoeuvre, so the bumper is over the marking exactly at fe.
        g = np.ones_like(t)
        for m in self.maneuvers:
            a, b = _span(t, m.f0 - 15, m.ff + 15)  # the taper is 1 outside this span
            d = np.maximum(m.f0 - 5 - t[a:b], t[a:b] - m.ff - 5)
            g[a:b] = np.minimum(g[a:b], np.clip(d / 10.0, 0.0, 1.0))
        return g

    def lane_mask(self, frames: np.ndarray, road: Road) -> np.ndarray:
        """Bit mask per frame of the lanes the body overlaps (two while it crosses a marking)."""
        key = (tuple(self.maneuvers), self.first, self.last, road)
        if self._mask_cache is None or self._mask_cache[0] != key:
            self._mask_cache = (key, self._lane_mask(np.arange(self.first, self.last + 1), road))
        table = self._mask_cache[1]
        return table[np.clip(np.asarray(frames) - self.first, 0, len(table) - 1)]

    def _lane_mask(self, frames: np.ndarray, road: Road) -> np.ndarray:
        x = self.x(frames, road)
        lo, hi = x - self.shape.width / 2, x + self.shape.width / 2
        mask = np.zeros(x.shape, dtype=np.int64)
        for k in range(road.n_lanes):
            inside = (hi > road.boundary_x(k)) & (lo < road.boundary_x(k + 1))
            mask |= np.where(inside, 1 << k, 0)
        return mask

    def lane_at(self, frame: int) -> int:
        lane = self.lane
        for m in self.maneuvers:
            if frame >= m.f0:
                lane = m.to_lane
        return lane

    def indicators(self, frames: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
        """(left_on, right_on) boolean per frame: the lamp is lit at that frame."""
        t = np.asarray(frames, dtype=np.float64)
        left = np.zeros(t.shape, dtype=bool)
        right = np.zeros(t.shape, dtype=bool)
        for b in self.blinks:
            cycle = ((t - b.start) * b.hz / fps + b.phase) % 1.0
            lit = (t >= b.start) & (t < b.stop) & (cycle < 0.5)
            if b.side == LEFT:
                left |= lit
            else:
                right |= lit
        return left, right


def _span(t: np.ndarray, lo: float, hi: float) -> tuple[int, int]:
    """Slice [a, b) of the ascending array ``t`` holding lo <= t <= hi (all of t if unsorted)."""
    if t.ndim != 1 or (len(t) > 1 and bool((np.diff(t) < 0).any())):
        return 0, len(t) if t.ndim == 1 else 0
    return int(np.searchsorted(t, lo, "left")), int(np.searchsorted(t, hi, "right"))


def _weighted_progress(t: np.ndarray, maneuvers: list[Maneuver],
                       weights: list[float]) -> np.ndarray:
    """Sum over manoeuvres of weight x lateral progress; on ascending frames only the frames
    inside each [f0, ff] are evaluated (progress is 0 before and 1 after)."""
    t = np.asarray(t, dtype=np.float64)
    out = np.zeros(t.shape)
    ascending = t.ndim == 1 and not bool((np.diff(t) < 0).any())
    for m, w in zip(maneuvers, weights, strict=True):
        if not ascending:
            out += w * lane_change_profile(m, t)
            continue
        a, b = int(np.searchsorted(t, m.f0, "left")), int(np.searchsorted(t, m.ff, "right"))
        out[a:b] += w * lane_change_profile(m, t[a:b])
        out[b:] += w
    return out


def lane_change_profile(m: Maneuver, frames: np.ndarray) -> np.ndarray:
    """Lateral progress 0 -> 1 over [f0, ff]: C1 piecewise cubic Hermite through 0.5 at fe.

    Both halves start/end at rest and share the slope at fe, chosen no larger than the monotone
    limit of either half so the vehicle never swings back.
    """
    t = np.asarray(frames, dtype=np.float64)
    slope = HERMITE_MONOTONE / (m.ff - m.f0)

    def hermite(t0: int, t1: int, p0: float, p1: float, m0: float, m1: float) -> np.ndarray:
        d = float(t1 - t0)
        h = np.clip((t - t0) / d, 0.0, 1.0)  # clipping holds p0 before and p1 after the segment
        h2 = h * h
        h3 = h2 * h
        return ((2 * h3 - 3 * h2 + 1) * p0 + (h3 - 2 * h2 + h) * d * m0
                + (3 * h2 - 2 * h3) * p1 + (h3 - h2) * d * m1)

    first = hermite(m.f0, m.fe, 0.0, 0.5, 0.0, slope)
    second = hermite(m.fe, m.ff, 0.5, 1.0, slope, 0.0)
    return np.where(t < m.fe, first, second)


@dataclass
class Scenario:
    """The whole plan of one drive; tracks, events and pixels are all derived from it."""

    record: int
    drive: int
    seed: int
    config: SynthConfig
    camera: Camera
    road: Road
    vehicles: list[VehiclePlan]
    sky: tuple[int, int, int]
    asphalt: tuple[int, int, int]
    verge: tuple[int, int, int]

    @property
    def n_frames(self) -> int:
        return self.config.frames

    @property
    def fps(self) -> float:
        return self.config.fps

    def maneuvers(self) -> list[tuple[VehiclePlan, Maneuver]]:
        pairs = [(v, m) for v in self.vehicles for m in v.maneuvers]
        return sorted(pairs, key=lambda p: (p[1].f0, p[1].fe, p[0].index))

    def detectable(self, v: VehiclePlan, frames: np.ndarray) -> np.ndarray:
        return detectable(v, frames, self.camera, self.road, self.fps)


# --- planning -----------------------------------------------------------------------------------

CAR_COLORS = [(235, 235, 235), (190, 190, 195), (40, 40, 45), (40, 40, 170), (150, 80, 30),
              (120, 120, 125), (50, 90, 40), (30, 150, 200), (90, 40, 110), (200, 200, 170)]
TRUCK_COLORS = [(240, 240, 240), (210, 210, 215), (160, 90, 40), (50, 50, 160), (60, 120, 60)]


def seeded_rng(seed: int, record: int, drive: int, stream: int) -> np.random.Generator:
    """Independent random stream ``stream`` of one drive: same inputs, same numbers."""
    return np.random.default_rng(np.random.SeedSequence([seed, record, drive, stream]))


def _new_vehicle(rng: np.random.Generator, index: int, cfg: SynthConfig, lane: int, first: int,
                 z: float, lane_speeds: tuple[float, ...]) -> VehiclePlan:
    r = rng.random()
    if r < cfg.truck_share:
        kind, category = "truck", 8
        shape = BodyShape(2.55, rng.uniform(3.4, 3.9), rng.uniform(10.0, 16.5))
        color = TRUCK_COLORS[rng.integers(len(TRUCK_COLORS))]
    elif r < cfg.truck_share + (1 - cfg.truck_share) * 0.2:
        kind, category = "van", 3
        shape = BodyShape(rng.uniform(1.95, 2.1), rng.uniform(1.9, 2.4), rng.uniform(4.8, 5.6))
        color = CAR_COLORS[rng.integers(len(CAR_COLORS))]
    else:
        kind, category = "car", 3
        shape = BodyShape(rng.uniform(1.72, 1.9), rng.uniform(1.40, 1.56), rng.uniform(4.1, 4.8))
        color = CAR_COLORS[rng.integers(len(CAR_COLORS))]
    wobble = (rng.uniform(0.03, 0.18), rng.uniform(60, 200), rng.uniform(0, 2 * np.pi))
    return VehiclePlan(index=index, kind=kind, category=category, shape=shape,
                       color=tuple(int(c) for c in color), lane=lane, first=first, last=first,
                       z_first=z, lane_speeds=lane_speeds, wobble=wobble)


def _trim_life(v: VehiclePlan, sim_end: int, fps: float) -> None:
    """Set ``v.last`` to the last frame before the vehicle leaves the simulated stretch."""
    v.last = sim_end
    v._z_cache = None
    z = v.z(np.arange(v.first, sim_end + 1), fps)
    out = np.flatnonzero((z > Z_RENDER_MAX) | (z < Z_BEHIND))
    if len(out):
        v.last = v.first + int(out[0]) - 1
    v._z_cache = None


def _frames(v: VehiclePlan) -> np.ndarray:
    return np.arange(v.first, v.last + 1)


class Occupancy:
    """Every accepted vehicle's distance and lane mask per frame of its life.

    A check gathers only the vehicles alive at the same time into small matrices, so gap
    acceptance stays cheap enough to try many start frames, and cost grows linearly with the
    drive's length.
    """

    def __init__(self, road: Road, fps: float):
        self.road, self.fps = road, fps
        self.rows: dict[int, tuple[int, int, np.ndarray, np.ndarray, float]] = {}

    def _row(self, v: VehiclePlan) -> tuple[int, int, np.ndarray, np.ndarray, float]:
        t = np.arange(v.first, v.last + 1)
        return v.first, v.last, v.z(t, self.fps), v.lane_mask(t, self.road), v.shape.length

    def put(self, v: VehiclePlan) -> None:
        self.rows[v.index] = self._row(v)

    def conflicts(self, v: VehiclePlan, since: int | None = None,
                  until: int | None = None) -> bool:
        """True when v comes closer than SAFE_GAP to any other vehicle sharing a lane
        (between frames ``since`` and ``until``, default its whole life)."""
        lo = v.first if since is None else max(v.first, since)
        hi = v.last if until is None else min(v.last, until)
        if lo > hi:
            return False
        others = [r for i, r in self.rows.items() if i != v.index and r[1] >= lo and r[0] <= hi]
        if not others:
            return False
        _, _, z, mask, length = self._row(v)
        z, mask = z[lo - v.first : hi - v.first + 1], mask[lo - v.first : hi - v.first + 1]
        n = hi - lo + 1
        oz = np.zeros((len(others), n))
        om = np.zeros((len(others), n), dtype=np.int64)
        ol = np.empty(len(others))
        for k, (first, last, rz, rm, rl) in enumerate(others):
            a, b = max(first, lo), min(last, hi)
            oz[k, a - lo : b - lo + 1] = rz[a - first : b - first + 1]
            om[k, a - lo : b - lo + 1] = rm[a - first : b - first + 1]
            ol[k] = rl
        shared = (om & mask) != 0
        if not shared.any():
            return False
        gap = np.maximum(oz, z) - np.minimum(oz + ol[:, None], z + length)
        return bool((shared & (gap < SAFE_GAP)).any())


def _ego_ok(v: VehiclePlan, road: Road, fps: float) -> bool:
    t = _frames(v)
    in_ego = (v.lane_mask(t, road) & (1 << road.ego_lane)) != 0
    return not bool((in_ego & (v.z(t, fps) < EGO_GAP)).any())


def detectable(v: VehiclePlan, frames: np.ndarray, camera: Camera, road: Road,
               fps: float) -> np.ndarray:
    """Frames where the detector sees the vehicle: in range, whole silhouette inside the image."""
    t = np.asarray(frames)
    z = v.z(t, fps)
    corners = box_corners(v.x(t, road), z, v.shape, Z_NEAR)
    bb = projected_bbox(camera, corners)
    m = EDGE_MARGIN
    return (
        (t >= v.first) & (t <= v.last)
        & (z >= Z_DETECT_MIN) & (z <= Z_DETECT_MAX)
        & (bb[:, 0] >= m) & (bb[:, 1] >= m)
        & (bb[:, 2] <= camera.width - 1 - m) & (bb[:, 3] <= camera.height - 1 - m)
        & (bb[:, 3] - bb[:, 1] >= MIN_HEIGHT_PX)
    )


def plan_drive(seed: int, record: int, drive: int, cfg: SynthConfig) -> Scenario:
    """The full plan of drive (record, drive) for ``seed``: same inputs, same plan."""
    cfg.validate()
    rng_scene = seeded_rng(seed, record, drive, 0)
    rng_traffic = seeded_rng(seed, record, drive, 1)
    rng_lc = seeded_rng(seed, record, drive, 2)
    rng_blink = seeded_rng(seed, record, drive, 3)

    k1, k2, k3, p1, p2 = (float(c) for c in cfg.distortion)
    camera = Camera(k1=k1, k2=k2, k3=k3, p1=p1, p2=p2)
    ego_lane = (cfg.lanes - 1) // 2 if cfg.lanes % 2 else int(rng_scene.integers(cfg.lanes // 2 - 1,
                                                                               cfg.lanes // 2 + 1))
    road = Road(n_lanes=cfg.lanes, ego_lane=ego_lane, ego_speed=float(rng_scene.uniform(24, 31)))
    gray = int(rng_scene.integers(80, 115))
    asphalt = (gray, gray, gray + int(rng_scene.integers(-4, 5)))
    sky = (int(rng_scene.integers(200, 240)), int(rng_scene.integers(180, 215)),
           int(rng_scene.integers(150, 190)))
    verge = (int(rng_scene.integers(50, 80)), int(rng_scene.integers(100, 130)),
             int(rng_scene.integers(90, 120)))

    fps = cfg.fps
    start, end = -cfg.preroll, cfg.frames - 1
    # Left lanes overtake the ego, right lanes fall behind; the ego lane pulls away slowly so
    # nothing ever closes in on the ego from ahead.
    lane_speeds = tuple(
        float(rng_scene.uniform(0.3, 1.2)) if lane == ego_lane
        else float((ego_lane - lane) * rng_scene.uniform(1.2, 2.4) + rng_scene.uniform(-0.4, 0.4))
        for lane in range(cfg.lanes)
    )
    # Mean spacing per lane so that about cfg.vehicles sit within the detection range.
    spacing = cfg.lanes * (Z_DETECT_MAX - Z_DETECT_MIN) / cfg.vehicles
    vehicles: list[VehiclePlan] = []
    occupancy = Occupancy(road, fps)

    def headway() -> float:
        return SAFE_GAP + 2.0 + float(rng_traffic.exponential(max(spacing - 12.0, 2.0)))

    def try_add(lane: int, first: int, z: float) -> float:
        """Add a vehicle if it fits; returns its length (0 when rejected)."""
        v = _new_vehicle(rng_traffic, len(vehicles), cfg, lane, first, z, lane_speeds)
        _trim_life(v, end, fps)
        if v.last < max(first, 0):
            return 0.0
        if not _ego_ok(v, road, fps) or occupancy.conflicts(v):
            return 0.0
        vehicles.append(v)
        occupancy.put(v)
        return v.shape.length

    # Initial traffic at the start of the pre-roll, then arrivals at the end of the stretch the
    # lane flows in from: far ahead for slower lanes, from behind for faster ones.
    for lane in range(cfg.lanes):
        speed = lane_speeds[lane]
        z = float(rng_traffic.uniform(Z_BEHIND, Z_BEHIND + spacing))
        while z < Z_RENDER_MAX - 20.0:
            z += try_add(lane, start, z) + headway()
        t = float(start)
        while True:
            t += headway() / abs(speed) * fps
            if t > end:
                break
            try_add(lane, int(t), Z_BEHIND + 0.5 if speed > 0 else Z_RENDER_MAX - 20.0)

    _plan_lane_changes(vehicles, occupancy, rng_lc, cfg, camera, road)
    _plan_blinks(vehicles, rng_blink, cfg, camera, road)
    manual = 0
    for v in sorted((v for v in vehicles if v.maneuvers), key=lambda v: v.maneuvers[0].f0):
        if rng_blink.random() < cfg.manual_label_prob:
            manual += 1
            v.manual_id = manual
    return Scenario(record=record, drive=drive, seed=seed, config=cfg, camera=camera, road=road,
                    vehicles=vehicles, sky=sky, asphalt=asphalt, verge=verge)


def _plan_lane_changes(vehicles: list[VehiclePlan], occupancy: Occupancy,
                       rng: np.random.Generator, cfg: SynthConfig, camera: Camera,
                       road: Road) -> None:
    """Give each vehicle about ``lc_rate`` lane changes per minute it is seen, where they fit.

    Each wanted lane change tries random start frames after the previous one until one keeps the
    vehicle detectable throughout and clear of every other vehicle (gap acceptance).
    """
    fps, n = cfg.fps, cfg.frames
    for v in vehicles:
        frames = np.arange(max(v.first, 0), min(v.last, n - 1) + 1)
        if len(frames) == 0:
            continue
        seen = frames[detectable(v, frames, camera, road, fps)]
        wanted = int(rng.poisson(cfg.lc_rate * len(seen) / fps / 60.0))
        cursor = int(seen[0]) if len(seen) else n
        for _ in range(wanted):
            # Scan forward from a random delay for the first start that fits (gap acceptance);
            # a failed scan moves the cursor on, so the next wanted change does not retry it.
            f0 = cursor + int(rng.integers(0, 40))
            for _try in range(60):
                later = seen[seen >= f0]
                if len(later) == 0:
                    break
                # Two draws per start frame: another direction or duration may fit the gap.
                m = _random_maneuver(rng, cfg, v, int(later[0]))
                if m is not None and not _accept(v, m, occupancy, camera, road, cfg):
                    m = _random_maneuver(rng, cfg, v, int(later[0]))
                    if m is not None and not _accept(v, m, occupancy, camera, road, cfg):
                        m = None
                if m is not None:
                    f0 = m.ff + 8
                    break
                f0 = int(later[0]) + 2
            cursor = f0
            if cursor >= n:
                break


def _random_maneuver(rng: np.random.Generator, cfg: SynthConfig, v: VehiclePlan,
                     f0: int) -> Maneuver | None:
    lane = v.lane_at(f0)
    options = [lane + d for d in (-1, 1) if 0 <= lane + d < cfg.lanes]
    to = int(options[rng.integers(len(options))])
    # Durations from the real R4D3 file: fe - f0 in 15..48, ff - fe in 10..61 frames.
    fe = f0 + int(rng.integers(15, 41))
    ff = fe + int(rng.integers(12, 46))
    blinker = int(rng.random() < cfg.blinker_prob)
    if ff > cfg.frames - 1:
        return None
    return Maneuver(f0, fe, ff, lane, to, blinker)


def _accept(v: VehiclePlan, m: Maneuver, occupancy: Occupancy, camera: Camera, road: Road,
            cfg: SynthConfig) -> bool:
    """Append ``m`` to ``v`` if the result is valid; otherwise leave ``v`` as it was."""
    old_last = v.last
    v.maneuvers.append(m)
    _trim_life(v, cfg.frames - 1, cfg.fps)
    window = np.arange(max(m.f0 - 10, 0), min(m.ff + 5, cfg.frames - 1) + 1)
    ok = (
        m.ff <= v.last
        and bool(detectable(v, window, camera, road, cfg.fps).all())
        and _ego_ok(v, road, cfg.fps)
        # Most clashes happen around the manoeuvre: check that short span before the whole life.
        and not occupancy.conflicts(v, since=m.f0, until=m.ff + 30)
        and not occupancy.conflicts(v, since=m.f0)
    )
    if ok:
        occupancy.put(v)
    else:
        v.maneuvers.pop()
        v.last = old_last
        v._z_cache = None
    return ok


def _plan_blinks(vehicles: list[VehiclePlan], rng: np.random.Generator, cfg: SynthConfig,
                 camera: Camera, road: Road) -> None:
    for v in vehicles:
        for m in v.maneuvers:
            if m.blinker:
                start = m.f0 - int(rng.integers(3, 13))
                stop = max(m.fe + 3, m.ff - int(rng.integers(0, 11)))
                v.blinks.append(Blink(start, stop, m.side, float(rng.random())))
        if rng.random() >= cfg.distractor_prob:
            continue
        frames = np.arange(max(v.first, 0), min(v.last, cfg.frames - 1) + 1)
        if len(frames) < 40:
            continue
        seen = frames[detectable(v, frames, camera, road, cfg.fps)]
        busy = np.zeros(len(seen), dtype=bool)
        for m in v.maneuvers:
            busy |= (seen >= m.f0 - 60) & (seen <= m.ff + 25)
        free = seen[~busy]
        if len(free) < 20:
            continue
        start = int(free[rng.integers(len(free))])
        length = int(rng.integers(15, 41))
        side = LEFT if rng.random() < 0.5 else RIGHT
        v.blinks.append(Blink(start, start + length, side, float(rng.random())))
