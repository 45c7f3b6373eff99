"""Texture of the static world (road, verges, guard rails) that moves with the ego.

A flat grey road gives Farneback almost nothing to track around a vehicle, yet the motion of the
context is the cue the paper's motion stream reads. Here every ground and guard-rail pixel shows a
noise texture fixed to the world: its coordinate along the road is the pixel's depth plus the
distance the ego has travelled, so it streams toward the camera with the right perspective.

To keep far rows from aliasing into flicker, each pixel shows the texture averaged over the depth
its footprint covers, taken from the texture's running sum along the road (two look-ups per pixel,
no per-frame filtering). Across the road a pixel covers less than a texel up to 100 m, so no filter
is needed there. Everything per frame is two ``cv2.remap`` calls on a precomputed band of rows.
"""

from __future__ import annotations

import cv2
import numpy as np

from lcprep.synth.geometry import Camera

TEXEL_Z = 0.2  # metres per texel along the road (perspective squeezes depth: features must be long)
TEXEL_X = 0.10  # metres per texel across it (and up the rails)
LEN_Z = 4096  # texels along the road: the pattern repeats every 819.2 m
LEN_X = 512  # texels across: repeats every 51.2 m
Z_MAX = 120.0  # no texture beyond (it averages out to nothing there anyway)
FADE = 50.0  # metres over which the amplitude fades to 0 before Z_MAX


def noise_texture(rng: np.random.Generator) -> np.ndarray:
    """(LEN_Z, LEN_X) float32, unit std: fine grain plus coarser patches, each column zero-mean
    (so its running sum is periodic)."""
    fine = _periodic_blur(rng.standard_normal((LEN_Z, LEN_X)).astype(np.float32), 1.2)
    coarse = _periodic_blur(rng.standard_normal((LEN_Z, LEN_X)).astype(np.float32), 6.0)
    t = fine / fine.std() + 0.8 * coarse / coarse.std()
    t -= t.mean(axis=0, keepdims=True)
    return (t / t.std()).astype(np.float32)


def _periodic_blur(a: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian blur of a tile that repeats (OpenCV's blur has no wrap-around border)."""
    p = int(4 * sigma) + 1
    padded = np.pad(a, p, mode="wrap")
    return cv2.GaussianBlur(padded, (0, 0), sigma)[p:-p, p:-p]


class SurfaceTexture:
    """Per-pixel texture look-ups for a camera and the world's static surfaces.

    ``rails``: lateral positions (m) of the guard rails, whose faces span heights ``rail_y``.
    ``amplitude(x)``: grey-level amplitude of the ground at lateral position x (asphalt vs verge).
    """

    def __init__(self, cam: Camera, rng: np.random.Generator, rails: tuple[float, ...],
                 rail_y: tuple[float, float], road_x: tuple[float, float],
                 amp_road: float, amp_verge: float, amp_rail: float):
        tex = noise_texture(rng)
        # Running sum along the road, periodic because each column is zero-mean.
        self.csum = np.cumsum(tex, axis=0, dtype=np.float64).astype(np.float32)
        self.csum = np.roll(self.csum, 1, axis=0)
        self.csum[0] = 0.0
        h, w = cam.height, cam.width
        v = np.arange(h, dtype=np.float64)[:, None] + 0.5
        u = np.arange(w, dtype=np.float64)[None, :] + 0.5
        depth0 = np.full((h, w), np.inf)  # near edge of the footprint (m)
        depth1 = np.full((h, w), np.inf)  # far edge
        across = np.zeros((h, w))  # lateral (ground) or height (rail) coordinate, m
        amp = np.zeros((h, w))
        # Ground: row v spans depths between its top and bottom edges.
        below = (v[:, 0] - 0.5) > cam.cy + 0.5
        rows = np.flatnonzero(below)
        if rows.size:
            top = v[rows, 0] - 0.5 - cam.cy
            z_far = cam.fy * cam.mount_height / top
            z_near = cam.fy * cam.mount_height / (top + 1.0)
            zc = cam.fy * cam.mount_height / (top + 0.5)
            x = (u - cam.cx) * zc[:, None] / cam.fx
            depth0[rows] = z_near[:, None]
            depth1[rows] = z_far[:, None]
            across[rows] = x
            on_road = (x >= road_x[0]) & (x <= road_x[1])
            amp[rows] = np.where(on_road, amp_road, amp_verge)
        # Guard rails: vertical planes at lateral xr, seen where their face covers the pixel.
        for xr in rails:
            side = np.sign(xr)
            du = (u - cam.cx)[0]
            ok = np.sign(du) == side
            cols = np.flatnonzero(ok)
            if not cols.size:
                continue
            dl = np.abs(du[cols]) - 0.5
            dl = np.maximum(dl, 1e-3)
            zc = cam.fx * abs(xr) / np.abs(du[cols])
            zn = cam.fx * abs(xr) / (dl + 1.0)
            zf = cam.fx * abs(xr) / dl
            yy = cam.mount_height - (v - cam.cy) * zc[None, :] / cam.fy  # height of the ray
            face = (yy >= rail_y[0]) & (yy <= rail_y[1]) & (zc[None, :] > 2.0)
            rr, cc = np.nonzero(face)
            depth0[rr, cols[cc]] = zn[cc]
            depth1[rr, cols[cc]] = zf[cc]
            across[rr, cols[cc]] = yy[rr, cc] * 3.0 + 17.0 * side  # any column of the noise
            amp[rr, cols[cc]] = amp_rail
        zmid = np.where(np.isfinite(depth0), (depth0 + np.minimum(depth1, 1e6)) / 2, np.inf)
        amp *= np.clip((Z_MAX - zmid) / FADE, 0.0, 1.0)
        amp[~np.isfinite(zmid)] = 0.0
        live = np.flatnonzero(amp.max(axis=1) > 0)
        self.r0, self.r1 = (int(live[0]), int(live[-1]) + 1) if live.size else (0, 0)
        sl = slice(self.r0, self.r1)
        d0 = np.minimum(depth0[sl], Z_MAX + 1.0) / TEXEL_Z
        d1 = np.minimum(depth1[sl], Z_MAX + 2.0) / TEXEL_Z
        d1 = np.maximum(d1, d0 + 1.0)  # at least a texel: near rows show the texture itself
        self.map_x = np.mod(across[sl] / TEXEL_X, LEN_X).astype(np.float32)
        # Depths in texels within one period; a frame adds its offset (< one period) and the
        # wrap-around border of the look-up does the rest (the running sum is periodic).
        self.map_z0 = np.mod(d0, LEN_Z).astype(np.float32)
        self.map_z1 = (np.mod(d0, LEN_Z) + (d1 - d0)).astype(np.float32)
        self.gain = (amp[sl] / (d1 - d0)).astype(np.float32)

    def delta(self, travelled: float) -> np.ndarray:
        """Signed grey-level offsets (float32) of rows r0..r1 after ``travelled`` metres."""
        off = float((travelled / TEXEL_Z) % LEN_Z)
        c0 = cv2.remap(self.csum, self.map_x, cv2.add(self.map_z0, off), cv2.INTER_LINEAR,
                       borderMode=cv2.BORDER_WRAP)
        c1 = cv2.remap(self.csum, self.map_x, cv2.add(self.map_z1, off), cv2.INTER_LINEAR,
                       borderMode=cv2.BORDER_WRAP)
        return cv2.multiply(cv2.subtract(c1, c0), self.gain)

    def apply(self, img: np.ndarray, travelled: float) -> None:
        """Add the texture to ``img`` (uint8 BGR) in place, rounded, saturating at 0 and 255."""
        if self.r1 <= self.r0:
            return
        d = self.delta(travelled)
        up = cv2.convertScaleAbs(cv2.max(d, 0.0))  # rounded, saturated uint8
        down = cv2.convertScaleAbs(cv2.min(d, 0.0))
        band = img[self.r0 : self.r1]
        cv2.add(band, cv2.merge((up, up, up)), dst=band)
        cv2.subtract(band, cv2.merge((down, down, down)), dst=band)
