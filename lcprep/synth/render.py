"""Pixels of a synthetic drive: the ego camera's view of the planned highway, frame by frame.

Everything is drawn with OpenCV polygon fills (anti-aliased, sub-pixel), never per pixel in
Python: a static background (sky, verge, asphalt, edge lines) is built once per drive, then each
frame adds the dashed lane markings and guard-rail posts streaming toward the camera at the ego's
speed, and the vehicles far to near, each a shaded box with shadow, rear window, bumper, plate,
rear lights and turn indicators.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import cv2
import numpy as np

from lcprep.synth.geometry import Camera, box_corners
from lcprep.synth.scenario import Z_NEAR, Z_RENDER_MAX, Scenario, VehiclePlan, seeded_rng
from lcprep.synth.texture import SurfaceTexture

SHIFT = 4  # fixed-point bits for sub-pixel polygon vertices
_SCALE = float(1 << SHIFT)
AMBER_ON = (0, 175, 255)
AMBER_OFF = (25, 65, 105)
RED_LIGHT = (35, 30, 165)

# Rear-face layout per kind: fractions (u0, h0, u1, h1) of the rear face, u from the vehicle's
# left (image left, seen from behind), h from the road up.
_LAYOUT = {
    "car": {
        "window": (0.12, 0.62, 0.88, 0.93), "bumper": (0.0, 0.08, 1.0, 0.28),
        "plate": (0.38, 0.30, 0.62, 0.40), "light_l": (0.02, 0.45, 0.24, 0.60),
        "light_r": (0.76, 0.45, 0.98, 0.60), "ind_l": (0.02, 0.45, 0.12, 0.60),
        "ind_r": (0.88, 0.45, 0.98, 0.60), "wheel_l": (0.06, 0.0, 0.24, 0.10),
        "wheel_r": (0.76, 0.0, 0.94, 0.10),
    },
    "van": {
        "window": (0.10, 0.62, 0.90, 0.90), "bumper": (0.0, 0.07, 1.0, 0.22),
        "plate": (0.38, 0.24, 0.62, 0.32), "light_l": (0.02, 0.30, 0.14, 0.58),
        "light_r": (0.86, 0.30, 0.98, 0.58), "ind_l": (0.02, 0.30, 0.14, 0.40),
        "ind_r": (0.86, 0.30, 0.98, 0.40), "wheel_l": (0.06, 0.0, 0.24, 0.08),
        "wheel_r": (0.76, 0.0, 0.94, 0.08),
    },
    "truck": {
        "window": None, "bumper": (0.03, 0.12, 0.97, 0.16),
        "plate": (0.42, 0.17, 0.58, 0.22), "light_l": (0.03, 0.17, 0.16, 0.23),
        "light_r": (0.84, 0.17, 0.97, 0.23), "ind_l": (0.17, 0.17, 0.25, 0.23),
        "ind_r": (0.75, 0.17, 0.83, 0.23), "wheel_l": (0.08, 0.0, 0.32, 0.11),
        "wheel_r": (0.68, 0.0, 0.92, 0.11),
    },
}


def _fill(img: np.ndarray, pts: np.ndarray, color) -> None:
    cv2.fillConvexPoly(img, np.rint(np.asarray(pts) * _SCALE).astype(np.int32), color,
                       lineType=cv2.LINE_AA, shift=SHIFT)


def _shade(color, k: float) -> tuple[int, int, int]:
    return tuple(int(min(255, max(0, c * k))) for c in color)


def background(scn: Scenario) -> np.ndarray:
    """The static part of every frame: sky, distant hills, verge, asphalt and edge lines."""
    cam, road = scn.camera, scn.road
    h, w = cam.height, cam.width
    img = np.empty((h, w, 3), dtype=np.uint8)
    horizon = int(np.ceil(cam.cy))
    rows = np.arange(h, dtype=np.float64)
    sky_top = np.array(_shade(scn.sky, 0.82), dtype=np.float64)
    sky = np.array(scn.sky, dtype=np.float64)
    k = np.clip(rows[:horizon] / max(horizon, 1), 0, 1)[:, None]
    img[:horizon] = (sky_top * (1 - k) + sky * k).astype(np.uint8)[:, None, :]
    verge = np.array(scn.verge, dtype=np.float64)
    z = cam.ground_z(np.maximum(rows[horizon:], cam.cy + 0.5))
    haze = (1.0 - np.exp(-z / 350.0))[:, None]  # far ground fades toward the sky colour
    img[horizon:] = (verge * (1 - haze) + sky * haze).astype(np.uint8)[:, None, :]
    # Low hills on the horizon (static: they are too far to move).
    rng = seeded_rng(scn.seed, scn.record, scn.drive, 9)
    xs = np.linspace(-50, w + 50, 14)
    hill = cam.cy - rng.uniform(4, 26, len(xs))
    poly = np.vstack([np.column_stack([xs, hill]), [[w + 50, cam.cy + 1], [-50, cam.cy + 1]]])
    cv2.fillPoly(img, [np.rint(poly * _SCALE).astype(np.int32)], _shade(scn.verge, 0.75),
                 lineType=cv2.LINE_AA, shift=SHIFT)

    far = 3000.0
    near = 1.0
    left = float(road.boundary_x(0)) - 0.8
    right = float(road.boundary_x(road.n_lanes)) + 2.5
    _fill(img, _ground_quad(scn, left, right, near, far), scn.asphalt)
    # Slightly darker wheel tracks in every lane give the road surface some structure.
    for lane in range(road.n_lanes):
        c = float(road.lane_center(lane))
        for off in (-0.8, 0.8):
            _fill(img, _ground_quad(scn, c + off - 0.35, c + off + 0.35, near, far),
                  _shade(scn.asphalt, 0.93))
    for k in (0, road.n_lanes):
        bx = float(road.boundary_x(k))
        half = road.marking_width / 2
        _fill(img, _ground_quad(scn, bx - half, bx + half, near, far), (225, 225, 225))
    # Continuous guard rails beside the road.
    for x in (left - 0.3, right + 0.3):
        _fill(img, _vertical_quad(scn, x, 0.45, 0.8, near + 1.0, far), (150, 155, 160))
    return img


def _ground_quad(scn: Scenario, x0: float, x1: float, z0: float, z1: float) -> np.ndarray:
    cam = scn.camera
    u, v = cam.project(np.array([x0, x1, x1, x0]), 0.0, np.array([z0, z0, z1, z1]))
    return np.column_stack([u, v])


def _vertical_quad(scn: Scenario, x: float, y0: float, y1: float, z0: float,
                   z1: float) -> np.ndarray:
    cam = scn.camera
    u, v = cam.project(x, np.array([y0, y0, y1, y1]), np.array([z0, z1, z1, z0]))
    return np.column_stack([u, v])


def _front_quad(scn: Scenario, x0: float, x1: float, y0: float, y1: float,
                z: float) -> np.ndarray:
    cam = scn.camera
    u, v = cam.project(np.array([x0, x1, x1, x0]), np.array([y0, y0, y1, y1]), z)
    return np.column_stack([u, v])


def _draw_road(img: np.ndarray, scn: Scenario, frame: int) -> None:
    road = scn.road
    travelled = road.ego_speed * frame / scn.fps
    half = road.marking_width / 2
    offset = travelled % road.dash_period
    starts = np.arange(0.0, 160.0, road.dash_period) - offset
    for k in range(1, road.n_lanes):
        bx = float(road.boundary_x(k))
        for z0 in starts:
            z1 = z0 + road.dash_length
            if z1 <= 1.0:
                continue
            _fill(img, _ground_quad(scn, bx - half, bx + half, max(z0, 1.0), z1), (225, 225, 225))
    post_offset = travelled % 4.0
    left = float(road.boundary_x(0)) - 1.1
    right = float(road.boundary_x(road.n_lanes)) + 2.8
    for z in np.arange(0.0, 70.0, 4.0) - post_offset:
        if z < 2.0:
            continue
        for x in (left, right):
            _fill(img, _front_quad(scn, x - 0.06, x + 0.06, 0.0, 0.8, z), (80, 80, 85))
    pole_offset = travelled % 50.0
    for z in np.arange(0.0, 160.0, 50.0) - pole_offset:
        if z < 3.0:
            continue
        x = right + 1.0
        _fill(img, _front_quad(scn, x - 0.12, x + 0.12, 0.0, 9.0, z), (70, 75, 80))


def lamp_boxes(scn: Scenario, v: VehiclePlan, frame: int) -> dict[str, tuple[float, ...]]:
    """Pixel boxes (u0, v0, u1, v1) of the rear-face parts at ``frame`` (tests use the lamps)."""
    cam = scn.camera
    x = float(v.x(np.array([frame]), scn.road)[0])
    z = float(v.z(np.array([frame]), scn.fps)[0])
    w, h = v.shape.width, v.shape.height
    out = {}
    for name, frac in _LAYOUT[v.kind].items():
        if frac is None:
            continue
        u0, h0, u1, h1 = frac
        uu, vv = cam.project(np.array([x - w / 2 + u0 * w, x - w / 2 + u1 * w]),
                             np.array([h1 * h, h0 * h]), z)
        out[name] = (float(uu[0]), float(vv[0]), float(uu[1]), float(vv[1]))
    return out


def _draw_vehicle(img: np.ndarray, scn: Scenario, v: VehiclePlan, frame: int, x: float,
                  z: float, left_on: bool, right_on: bool) -> None:
    cam = scn.camera
    s = v.shape
    corners = box_corners(np.array([x]), np.array([z]), s, Z_NEAR)[0]
    u, vv = cam.project(corners[:, 0], corners[:, 1], corners[:, 2])
    p = np.column_stack([u, vv])
    # Shadow on the road, a little wider than the body.
    _fill(img, _ground_quad(scn, x - s.width / 2 - 0.15, x + s.width / 2 + 0.15,
                            max(z - 0.3, Z_NEAR), max(z + s.length, Z_NEAR + 0.1)),
          _shade(scn.asphalt, 0.45))
    body = v.color
    if x - s.width / 2 > 0:  # left flank faces the camera
        _fill(img, p[[0, 2, 6, 4]], _shade(body, 0.72))
    if x + s.width / 2 < 0:  # right flank faces the camera
        _fill(img, p[[1, 3, 7, 5]], _shade(body, 0.72))
    if s.height < cam.mount_height:  # roof seen from above
        _fill(img, p[[2, 3, 7, 6]], _shade(body, 1.12))
    if z < Z_NEAR:
        return
    _fill(img, p[[0, 1, 3, 2]], body)
    parts = lamp_boxes(scn, v, frame)

    def rect(name: str, color) -> None:
        if name in parts:
            u0, v0, u1, v1 = parts[name]
            _fill(img, np.array([[u0, v0], [u1, v0], [u1, v1], [u0, v1]]), color)

    rect("wheel_l", (25, 25, 25))
    rect("wheel_r", (25, 25, 25))
    rect("bumper", _shade(body, 0.55) if v.kind != "truck" else (45, 45, 50))
    if "window" in parts:
        rect("window", (70, 55, 45))
    else:  # truck: the seam between the two rear doors
        _fill(img, _front_quad(scn, x - 0.02, x + 0.02, s.height * 0.2, s.height * 0.97, z),
              _shade(body, 0.6))
    rect("plate", (215, 215, 215))
    rect("light_l", RED_LIGHT)
    rect("light_r", RED_LIGHT)
    rect("ind_l", AMBER_ON if left_on else AMBER_OFF)
    rect("ind_r", AMBER_ON if right_on else AMBER_OFF)


@functools.lru_cache(maxsize=2)  # drives of a run share their camera: one inversion
def _lens(cam: Camera) -> tuple[int, int, tuple[np.ndarray, np.ndarray] | None]:
    """Margins (x, y) of the ideal canvas that the distorted image needs, and the maps from the
    camera's pixels into that canvas (None without distortion)."""
    if not cam.distorted:
        return 0, 0, None
    uu, vv = cam.undistort_grid()
    mx = int(math.ceil(max(0.0, -float(uu.min()), float(uu.max()) - (cam.width - 1)))) + 3
    my = int(math.ceil(max(0.0, -float(vv.min()), float(vv.max()) - (cam.height - 1)))) + 3
    return mx, my, ((uu + mx).astype(np.float32), (vv + my).astype(np.float32))


def surface_texture(scn: Scenario) -> SurfaceTexture:
    road = scn.road
    left = float(road.boundary_x(0)) - 0.8
    right = float(road.boundary_x(road.n_lanes)) + 2.5
    return SurfaceTexture(scn.camera, seeded_rng(scn.seed, scn.record, scn.drive, 11),
                          rails=(left - 0.3, right + 0.3), rail_y=(0.45, 0.8),
                          road_x=(left, right), amp_road=10.0, amp_verge=18.0, amp_rail=14.0)


class Renderer:
    """Draws frames of one planned drive; construct once, call ``frame(i)`` in any order.

    The world is drawn once per frame on an ideal (undistorted) canvas, wider than the image by
    what the lens pulls in at the borders. ``frame`` is the ideal image, in the labels' geometry;
    ``camera_frame`` the same picture through the lens (what the camera, and the raw video, sees).
    """

    def __init__(self, scn: Scenario):
        self.scn = scn
        cam = scn.camera
        self.mx, self.my, self._lens_maps = _lens(cam)
        wide = dataclasses.replace(cam, width=cam.width + 2 * self.mx, height=cam.height + 2 * self.my,
                                   cx=cam.cx + self.mx, cy=cam.cy + self.my)
        self.rscn = dataclasses.replace(scn, camera=wide)  # the scene as the wide canvas sees it
        self.base = background(self.rscn)
        self.texture = surface_texture(self.rscn) if scn.config.texture else None
        frames = np.arange(scn.n_frames)
        self.states = []
        for v in scn.vehicles:
            lo, hi = max(v.first, 0), min(v.last, scn.n_frames - 1)
            if lo > hi:
                continue
            t = frames[lo : hi + 1]
            left, right = v.indicators(t, scn.fps)
            self.states.append((v, lo, hi, v.x(t, scn.road), v.z(t, scn.fps), left, right))

    def _crop(self, img: np.ndarray) -> np.ndarray:
        cam = self.scn.camera
        if not (self.mx or self.my):
            return img
        return np.ascontiguousarray(img[self.my : self.my + cam.height, self.mx : self.mx + cam.width])

    def _road(self, i: int) -> np.ndarray:
        img = self.base.copy()
        if self.texture is not None:
            self.texture.apply(img, self.scn.road.ego_speed * i / self.scn.fps)
        _draw_road(img, self.rscn, i)
        return img

    def road_frame(self, i: int) -> np.ndarray:
        """Frame ``i`` without any vehicle (tests compare against it)."""
        return self._crop(self._road(i))

    def frame(self, i: int, exclude: frozenset[int] = frozenset()) -> np.ndarray:
        """Frame ``i`` (ideal, undistorted); vehicles whose index is in ``exclude`` are left out."""
        return self._crop(self._canvas(i, exclude))

    def camera_frame(self, i: int, exclude: frozenset[int] = frozenset()) -> np.ndarray:
        """Frame ``i`` as the camera sees it, through the lens (the ideal frame without distortion)."""
        return self.views(i, exclude)[1]

    def views(self, i: int, exclude: frozenset[int] = frozenset()) -> tuple[np.ndarray, np.ndarray]:
        """(ideal frame, camera frame) of one render."""
        canvas = self._canvas(i, exclude)
        ideal = self._crop(canvas)
        if self._lens_maps is None:
            return ideal, ideal
        # Bilinear: the lens blurs a little; cubic would ring on the anti-aliased edges.
        return ideal, cv2.remap(canvas, *self._lens_maps, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

    def _canvas(self, i: int, exclude: frozenset[int]) -> np.ndarray:
        img = self._road(i)
        visible = []
        for v, lo, hi, x, z, left, right in self.states:
            if lo <= i <= hi and v.index not in exclude:
                k = i - lo
                if -v.shape.length < z[k] <= Z_RENDER_MAX:
                    visible.append((z[k], v, x[k], left[k], right[k]))
        for z, v, x, lon, ron in sorted(visible, key=lambda s: (-s[0], s[1].index)):
            _draw_vehicle(img, self.rscn, v, i, float(x), float(z), bool(lon), bool(ron))
        return img


__all__ = ["Renderer", "background", "lamp_boxes", "surface_texture"]
