"""Camera and road geometry of a synthetic drive: pure numpy, no pixels.

World frame (metres): X to the right of the camera, Y up from the road, Z forward. The ego camera
looks straight ahead with no pitch or roll, so the horizon is the row ``cy`` and a point on the road
projects with ``v = cy + fy * cam_height / Z``. All geometry (contours, boxes, labels) is in these
ideal, undistorted pixels, as the dataset's labels are. The lens adds radial and tangential
distortion (OpenCV's model, coefficients written to the intrinsics): the camera's image, and so
the raw video, is the ideal picture seen through it (``distort`` / ``distortion_source_maps``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lcprep.prevention.model import Intrinsics


@dataclass(frozen=True)
class Camera:
    width: int = 1920
    height: int = 600
    fx: float = 1100.0
    fy: float = 1100.0
    cx: float = 960.0
    cy: float = 260.0
    mount_height: float = 1.65  # metres above the road
    # Lens distortion, OpenCV model (k1, k2, p1, p2, k3 in OpenCV's order, written as the dataset
    # orders them: k1 k2 k3 p1 p2). 0 everywhere: a pinhole camera.
    k1: float = 0.0
    k2: float = 0.0
    k3: float = 0.0
    p1: float = 0.0
    p2: float = 0.0

    def project(self, x, y, z) -> tuple[np.ndarray, np.ndarray]:
        """World points (any broadcastable shapes, z > 0) to pixel coordinates (u, v)."""
        z = np.asarray(z, dtype=np.float64)
        u = self.cx + self.fx * np.asarray(x, dtype=np.float64) / z
        v = self.cy + self.fy * (self.mount_height - np.asarray(y, dtype=np.float64)) / z
        return u, v

    def ground_z(self, v: float) -> float:
        """Distance of the road point seen at image row ``v`` (below the horizon)."""
        return self.fy * self.mount_height / (v - self.cy)

    def intrinsics(self) -> Intrinsics:
        return Intrinsics(
            width=self.width, height=self.height, fx=self.fx, sk=0.0, cx=self.cx, fy=self.fy,
            cy=self.cy, k1=self.k1, k2=self.k2, k3=self.k3, p1=self.p1, p2=self.p2,
        )

    @property
    def distorted(self) -> bool:
        return any(c != 0.0 for c in (self.k1, self.k2, self.k3, self.p1, self.p2))

    def distort(self, u, v) -> tuple[np.ndarray, np.ndarray]:
        """Ideal (undistorted) pixels to where the lens puts them: OpenCV's forward model, the
        one ``initUndistortRectifyMap`` evaluates (so undistorting inverts it exactly)."""
        x = (np.asarray(u, dtype=np.float64) - self.cx) / self.fx
        y = (np.asarray(v, dtype=np.float64) - self.cy) / self.fy
        r2 = x * x + y * y
        radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3))
        xd = x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x)
        yd = y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y
        return self.cx + self.fx * xd, self.cy + self.fy * yd

    def undistort_grid(self) -> tuple[np.ndarray, np.ndarray]:
        """For every pixel of the camera's (distorted) image, the ideal pixel it shows (float64
        (H, W) arrays of u and v, at pixel centres' integer coordinates as OpenCV counts them):
        the forward model inverted by Newton's method to 1e-9 px."""
        v, u = np.mgrid[0 : self.height, 0 : self.width].astype(np.float64)
        uu, vv = u.copy(), v.copy()
        for _ in range(30):
            du, dv = self.distort(uu, vv)
            eu, ev = du - u, dv - v
            if max(float(np.abs(eu).max()), float(np.abs(ev).max())) < 1e-9:
                break
            # Jacobian by central differences (0.01 px): the model is smooth.
            h = 0.01
            ux, vx = self.distort(uu + h, vv)
            uy, vy = self.distort(uu, vv + h)
            a, b = (ux - du) / h, (uy - du) / h
            c, d = (vx - dv) / h, (vy - dv) / h
            det = a * d - b * c
            uu -= (d * eu - b * ev) / det
            vv -= (a * ev - c * eu) / det
        return uu, vv


@dataclass(frozen=True)
class Road:
    """A straight one-way highway; lanes numbered 0 (leftmost) to n_lanes - 1."""

    n_lanes: int = 3
    ego_lane: int = 1
    lane_width: float = 3.6
    ego_speed: float = 27.0  # m/s; sets how fast dashes and posts stream toward the camera
    dash_length: float = 3.0
    dash_period: float = 12.0
    marking_width: float = 0.15

    def lane_center(self, lane) -> np.ndarray:
        return (np.asarray(lane, dtype=np.float64) - self.ego_lane) * self.lane_width

    def boundary_x(self, k) -> np.ndarray:
        """Lateral position of marking ``k`` (0 = left edge line, n_lanes = right edge line)."""
        return (np.asarray(k, dtype=np.float64) - self.ego_lane - 0.5) * self.lane_width

    def marking_between(self, lane_a: int, lane_b: int) -> float:
        """Lateral position of the marking separating two adjacent lanes."""
        if abs(lane_a - lane_b) != 1:
            raise ValueError(f"lanes {lane_a} and {lane_b} are not adjacent")
        return float(self.boundary_x(max(lane_a, lane_b)))


@dataclass(frozen=True)
class BodyShape:
    """A vehicle as a box: width W, height H, length L (metres)."""

    width: float
    height: float
    length: float


def box_corners(x: np.ndarray, z_rear: np.ndarray, shape: BodyShape, z_near: float) -> np.ndarray:
    """The 8 corners of the body box per frame, (n, 8, 3) as X, Y, Z.

    The rear is clipped to ``z_near`` so a vehicle alongside the ego still projects sanely.
    """
    x = np.asarray(x, dtype=np.float64)
    z0 = np.maximum(np.asarray(z_rear, dtype=np.float64), z_near)
    z1 = np.maximum(np.asarray(z_rear, dtype=np.float64) + shape.length, z_near + 0.1)
    hw = shape.width / 2.0
    out = np.empty(x.shape + (8, 3))
    i = 0
    for zz in (z0, z1):
        for yy in (0.0, shape.height):
            for dx in (-hw, hw):
                out[..., i, 0] = x + dx
                out[..., i, 1] = yy
                out[..., i, 2] = zz
                i += 1
    return out


def projected_bbox(camera: Camera, corners: np.ndarray) -> np.ndarray:
    """(n, 4) u0 v0 u1 v1 of the projected corners: the bounding box of the silhouette."""
    u, v = camera.project(corners[..., 0], corners[..., 1], corners[..., 2])
    return np.stack([u.min(-1), v.min(-1), u.max(-1), v.max(-1)], axis=-1)


def resample_outline(outline: np.ndarray, n_points: int) -> np.ndarray:
    """``n_points`` points evenly spaced along a closed polygon's perimeter, starting at vertex 0."""
    closed = np.vstack([outline, outline[:1]])
    seg = np.diff(closed, axis=0)
    seg_len = np.hypot(seg[:, 0], seg[:, 1])
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    s = np.arange(n_points) * (cum[-1] / n_points)
    idx = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    t = (s - cum[idx]) / np.where(seg_len[idx] > 0, seg_len[idx], 1.0)
    return closed[idx] + seg[idx] * t[:, None]


def perimeter(outline: np.ndarray) -> float:
    closed = np.vstack([outline, outline[:1]])
    d = np.diff(closed, axis=0)
    return float(np.hypot(d[:, 0], d[:, 1]).sum())
