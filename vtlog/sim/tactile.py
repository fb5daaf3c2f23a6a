"""GelSight renderer: depth map of the contact -> RGB-shaded elastomer image with moving markers.

Per sensor (precomputed once per episode): a light grey elastomer background with a smooth
colour cast and vignette, a regular marker grid with small manufacturing jitter, the
object's surface texture (twice the sensor size so it can slide) and a pool of noise frames.
Per frame: the indentation depth map (Hertz profile of the contact shape, modulated by
texture), photometric shading from three coloured lights (red from the left, green from
the top, blue from the right, as a GelSight's LEDs), markers displaced by shear (stuck
region) and by the indentation (pushed outward), and sensor noise. All vectorised numpy /
cv2 in float32; markers are drawn in one cv2.fillPoly call.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from vtlog.sim.objects import ObjectInstance
from vtlog.sim.textures import surface_texture

FloatImage = npt.NDArray[np.float32]
ByteImage = npt.NDArray[np.uint8]

CURVATURE_PX_PER_MM = 2.0
"""Contact curvature radius in sensor pixels (at 200 px width) per mm of object curvature."""
SHADING_GAIN = 85.0


@dataclass(frozen=True)
class TactileFrame:
    """The contact state that the renderer turns into one GelSight frame."""

    depth_px: float
    """Intended max indentation (px); the rendered map's maximum is the truth."""
    center: tuple[float, float]
    """Contact centre in reference pixels (200x150 frame)."""
    shear: tuple[float, float]
    """Tangential displacement of the stuck gel region, reference px."""
    slip_ratio: float
    """Fraction of the contact that is slipping (0: all stuck, 1: gross slip)."""
    surface_offset: tuple[float, float]
    """How far the object surface has slid over the gel, reference px (moves the texture)."""


class GelSightRenderer:
    """Renders the GelSight frames of one episode (one sensor, one object instance)."""

    def __init__(
        self,
        instance: ObjectInstance,
        rng: np.random.Generator,
        width: int = 200,
        height: int = 150,
        setup_seed: int | None = None,
    ):
        self.width = width
        self.height = height
        self.scale = width / 200.0
        self.instance = instance
        ys, xs = np.mgrid[0:height, 0:width].astype(np.float32)
        self._xs = xs
        self._ys = ys
        # Sensor setup (elastomer, markers, noise) and object texture are cached per process,
        # keyed by seeds: a session's grasps share one sensor and reuse never changes a pixel.
        setup = int(rng.integers(0, 2**31 - 1)) if setup_seed is None else setup_seed
        self._background, self._markers, self._noise = _sensor_setup(width, height, setup)
        half = 1.6 * self.scale
        self._square = np.array([[-half, -half], [half, -half], [half, half], [-half, half]], np.float32)
        # Printed labels are flat to the touch: the gel sees them as a smooth surface.
        family = "smooth" if instance.texture == "printed" else instance.texture
        self._texture = _texture(family, instance.texture_seed, width, height)
        self._texture_amp = 0.5 * instance.texture_amplitude
        self._rng = rng
        radius = CURVATURE_PX_PER_MM * instance.curvature_mm * self.scale
        shape = instance.shape
        # Principal radii of the contact (x across the pad, y along it); inf: flat direction.
        if shape == "elongated":
            self._radii = (radius, radius * 7.0)
        elif shape in ("bottle", "can", "cup"):
            self._radii = (radius, math.inf)
        elif shape == "ellipsoid":
            self._radii = (radius, radius * 1.25)
        else:
            self._radii = (radius, radius)
        self._tilt = math.radians(instance.tilt_deg * 2.0)

    def depth_map(self, frame: TactileFrame) -> FloatImage:
        """The indentation depth map (px) of a contact state, at the output resolution."""
        if frame.depth_px <= 0.0:
            return np.zeros((self.height, self.width), np.float32)
        cx = frame.center[0] * self.scale
        cy = frame.center[1] * self.scale
        dx = self._xs - cx
        dy = self._ys - cy
        cos_t, sin_t = math.cos(self._tilt), math.sin(self._tilt)
        du = dx * cos_t + dy * sin_t
        dv = -dx * sin_t + dy * cos_t
        rx, ry = self._radii
        if self.instance.shape == "box":
            # Flat face with rounded edges: a plateau that spreads as the edge fillet sinks in.
            half_w, half_h, fillet = 0.22 * self.width, 0.2 * self.height, 16.0 * self.scale
            q = (np.maximum(np.abs(du) - half_w, 0.0) ** 2 + np.maximum(np.abs(dv) - half_h, 0.0) ** 2) / (
                2 * fillet
            )
        else:
            q = du * du / (2 * rx)
            if math.isfinite(ry):
                q = q + dv * dv / (2 * ry)
        depth = np.maximum(frame.depth_px * self.scale - q, 0.0)
        ox = round(frame.surface_offset[0] * self.scale) % self.width
        oy = round(frame.surface_offset[1] * self.scale) % self.height
        tex = self._texture[oy : oy + self.height, ox : ox + self.width]
        depth = depth * (1.0 + self._texture_amp * tex)
        return np.asarray(np.maximum(depth, 0.0) / self.scale, np.float32)

    def render(self, frame: TactileFrame) -> tuple[ByteImage, FloatImage]:
        """One BGR frame and its true depth map (px, at the output resolution)."""
        depth = self.depth_map(frame)
        img = self._background.copy()
        if frame.depth_px > 0.0:
            gx = cv2.Sobel(depth, cv2.CV_32F, 1, 0, ksize=3) * (1.0 / 8.0)
            gy = cv2.Sobel(depth, cv2.CV_32F, 0, 1, ksize=3) * (1.0 / 8.0)
            gain = SHADING_GAIN
            img[..., 2] += gain * gx  # red light from the left lights slopes facing left
            img[..., 1] += gain * 0.9 * gy
            img[..., 0] -= gain * gx
            img += (2.0 * depth)[..., None]
            smooth = cv2.GaussianBlur(depth, (0, 0), sigmaX=5.0 * self.scale)
        else:
            smooth = None
        markers = self._markers
        if smooth is not None:
            xi = np.clip(markers[:, 0].astype(np.int32), 1, self.width - 2)
            yi = np.clip(markers[:, 1].astype(np.int32), 1, self.height - 2)
            level = smooth[yi, xi] / max(frame.depth_px, 1e-3)
            # Stuck contact moves as a whole; where it slips, the traction (hence the gel's
            # shear) follows the local pressure, so the rim relaxes first (partial slip).
            stuck = np.clip(4.0 * level, 0.0, 1.0)
            slipping = np.sqrt(np.clip(level, 0.0, 1.0))
            weight = np.where(
                level > 0.02, (1.0 - frame.slip_ratio) * stuck + frame.slip_ratio * slipping, 0.0
            )
            shear = np.array(frame.shear, np.float32) * self.scale
            # Central differences at the markers only: the smooth field's gradient elsewhere is unused.
            sgx = 0.5 * (smooth[yi, xi + 1] - smooth[yi, xi - 1])
            sgy = 0.5 * (smooth[yi + 1, xi] - smooth[yi - 1, xi])
            # Indentation pushes the gel surface (and its markers) outward from the contact.
            push = -2.5 * self.scale * np.stack([sgx, sgy], axis=1)
            markers = markers + weight[:, None] * shear[None, :] + push
        # Markers are small dark squares (as printed on real gels), drawn in one fillPoly call
        # at 1/16 px precision and softened by the optics.
        mask = np.zeros((self.height, self.width), np.uint8)
        corners = np.round((markers[:, None, :] + self._square[None, :, :]) * 16).astype(np.int32)
        cv2.fillPoly(mask, list(corners), 255, cv2.LINE_AA, shift=4)
        mask = np.asarray(cv2.GaussianBlur(mask, (3, 3), 0), np.uint8)
        dark = 1.0 - (0.78 / 255.0) * mask.astype(np.float32)
        img *= dark[..., None]
        img += self._noise[int(self._rng.integers(0, len(self._noise)))]
        return np.clip(img, 0, 255).astype(np.uint8), depth


def _make_background(width: int, height: int, rng: np.random.Generator) -> FloatImage:
    """Light grey elastomer with a per-sensor colour cast (LED falloff) and vignette."""
    ys, xs = np.mgrid[0:height, 0:width].astype(np.float32)
    u = xs / width - 0.5
    v = ys / height - 0.5
    base = np.array([200.0, 198.0, 190.0], np.float32) + rng.normal(0.0, 5.0, 3).astype(np.float32)
    cast = rng.normal(1.0, 0.15, 3).astype(np.float32)
    bg = np.empty((height, width, 3), np.float32)
    bg[..., 0] = base[0] - 22.0 * cast[0] * u + 6.0 * v  # blue towards the left LED
    bg[..., 1] = base[1] - 14.0 * cast[1] * v  # green from the top
    bg[..., 2] = base[2] + 24.0 * cast[2] * u  # red/pink towards the right
    vignette = 1.0 - 0.35 * (u**2 + v**2)
    return np.asarray(bg * vignette[..., None], np.float32)


def _make_markers(width: int, height: int, rng: np.random.Generator) -> FloatImage:
    """Regular marker grid (12 columns, as on the real gels) with a small rotation and per-marker jitter."""
    spacing = width / 12.0
    cols = np.arange(12, dtype=np.float32) * spacing + spacing / 2
    rows_n = round(height / spacing)
    rows = np.arange(rows_n, dtype=np.float32) * spacing + (height - (rows_n - 1) * spacing) / 2
    gx, gy = np.meshgrid(cols, rows)
    pts = np.stack([gx.ravel(), gy.ravel()], axis=1)
    angle = rng.normal(0.0, 0.015)
    centre = np.array([width / 2, height / 2], np.float32)
    rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]], np.float32)
    pts = (pts - centre) @ rot.T + centre
    pts += rng.normal(0.0, 0.25 * (width / 200.0), pts.shape).astype(np.float32)
    return pts.astype(np.float32)


@functools.lru_cache(maxsize=8)
def _sensor_setup(width: int, height: int, setup: int) -> tuple[FloatImage, FloatImage, list[FloatImage]]:
    rng = np.random.default_rng(setup)
    background = _make_background(width, height, rng)
    markers = _make_markers(width, height, rng)
    noise = [rng.standard_normal((height, width, 3), dtype=np.float32) * 2.2 for _ in range(4)]
    return background, markers, noise


@functools.lru_cache(maxsize=16)
def _texture(family: str, seed: int, width: int, height: int) -> FloatImage:
    return surface_texture(family, (2 * height, 2 * width), width / 200.0, np.random.default_rng(seed))
