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
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from vtlog.sim.objects import ObjectInstance
from vtlog.sim.textures import byte_normal_quantiles, surface_texture

FloatImage = npt.NDArray[np.float32]
ByteImage = npt.NDArray[np.uint8]

GEL_PX_PER_MM = 12.5
"""In-plane GelSight pixels per mm at the reference 200x150 frame (a 16 x 12 mm pad)."""
CURVATURE_PX_PER_MM = 2.0
"""Contact curvature radius in sensor pixels (at 200 px width) per mm of object curvature."""
SHADING_GAIN = 85.0
SMOOTH_DOWNSAMPLE = 4
"""The smooth indentation field (markers' displacement) is computed at this fraction of the size."""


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
        *,
        markers: bool = True,
    ):
        """``markers=False`` leaves the marker grid out (as on the gels of taxim's calibration)."""
        self.width = width
        self.markers = markers
        self.height = height
        self.scale = width / 200.0
        self.instance = instance
        ys, xs = np.mgrid[0:height, 0:width].astype(np.float32)
        self._xs = xs
        self._ys = ys
        # Sensor setup (elastomer, markers, noise) and object texture are cached per process,
        # keyed by seeds: a session's grasps share one sensor and reuse never changes a pixel.
        setup = int(rng.integers(0, 2**31 - 1)) if setup_seed is None else setup_seed
        self._background, self._markers = _sensor_setup(width, height, setup)
        self._noise_frames = _noise_frames(width, height, setup)
        half = 1.6 * self.scale
        self._square = np.array([[-half, -half], [half, -half], [half, half], [-half, half]], np.float32)
        # Printed labels are flat to the touch: the gel sees them as a smooth surface.
        family = "smooth" if instance.texture == "printed" else instance.texture
        self._texture_amp = 0.5 * instance.texture_amplitude
        self._texture_factor = _texture_factor(
            family, instance.texture_seed, width, height, self._texture_amp
        )
        self._profile_key: tuple[float, float] | None = None
        self._profile_q: FloatImage | None = None
        self._planes = tuple(np.ascontiguousarray(self._background[..., c]) for c in range(3))
        self._mask = np.zeros((height, width), np.uint8)
        self._shading_cache: _Shading | None = None
        self._marked_cache: tuple[TactileFrame, npt.NDArray[np.int16], FloatImage] | None = None
        self._noisy: dict[int, ByteImage] = {}
        """The current contact state's frames by noise index (see render)."""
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

    def _profile(self, center: tuple[float, float]) -> FloatImage:
        """The contact's indentation profile ``q`` (px) around a centre: depth = max(d - q, 0).
        It depends only on the centre (fixed within an episode), so it is kept for the last one."""
        if self._profile_key == center and self._profile_q is not None:
            return self._profile_q
        cx = center[0] * self.scale
        cy = center[1] * self.scale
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
        self._profile_key = center
        self._profile_q = np.asarray(q, np.float32)
        return self._profile_q

    def depth_map(self, frame: TactileFrame) -> FloatImage:
        """The indentation depth map (px) of a contact state, at the output resolution."""
        if frame.depth_px <= 0.0:
            return np.zeros((self.height, self.width), np.float32)
        q = self._profile(frame.center)
        depth = np.subtract(np.float32(frame.depth_px * self.scale), q)
        np.maximum(depth, 0.0, out=depth)
        ox = round(frame.surface_offset[0] * self.scale) % self.width
        oy = round(frame.surface_offset[1] * self.scale) % self.height
        # The texture factor (1 + amp * texture) is precomputed over the whole (slidable) texture.
        np.multiply(depth, self._texture_factor[oy : oy + self.height, ox : ox + self.width], out=depth)
        np.maximum(depth, 0.0, out=depth)
        if self.scale != 1.0:
            depth /= np.float32(self.scale)
        return depth

    def _shading(self, frame: TactileFrame) -> _Shading:
        """The depth map, the shaded elastomer planes and the smooth indentation field of a
        contact state. They depend only on depth, centre and surface offset, which often hold
        still for many frames (a held grasp), so the last one is kept."""
        key = (frame.depth_px, frame.center, frame.surface_offset)
        if self._shading_cache is not None and self._shading_cache.key == key:
            return self._shading_cache
        depth = self.depth_map(frame)
        # Shaded per colour plane (no strided channel access), merged once per contact state.
        bg_b, bg_g, bg_r = self._planes
        smooth: FloatImage | None = None
        if frame.depth_px > 0.0:
            # Photometric shading from the three LEDs: red light from the left lights slopes
            # facing left (blue the opposite), green from the top; deeper gel is brighter.
            gx = cv2.Sobel(depth, cv2.CV_32F, 1, 0, ksize=3, scale=SHADING_GAIN / 8.0)
            gy = cv2.Sobel(depth, cv2.CV_32F, 0, 1, ksize=3, scale=SHADING_GAIN * 0.9 / 8.0)
            lift = cv2.add(depth, depth)
            image = cv2.merge(
                (
                    cv2.add(cv2.subtract(bg_b, gx), lift),
                    cv2.add(cv2.add(bg_g, gy), lift),
                    cv2.add(cv2.add(bg_r, gx), lift),
                )
            )
            # The gel's large-scale deformation (sigma 5 px), only ever read at the markers:
            # blurred at quarter resolution, 15x cheaper than at full size, and as smooth.
            quarter = cv2.resize(
                depth,
                (self.width // SMOOTH_DOWNSAMPLE, self.height // SMOOTH_DOWNSAMPLE),
                interpolation=cv2.INTER_AREA,
            )
            smooth = np.asarray(
                cv2.GaussianBlur(quarter, (0, 0), sigmaX=5.0 * self.scale / SMOOTH_DOWNSAMPLE), np.float32
            )
        else:
            image = self._background
        # +0.5: the marked frame is truncated to whole grey levels (see _marked), so this rounds.
        self._shading_cache = _Shading(key, depth, np.asarray(cv2.add(image, 0.5), np.float32), smooth)
        return self._shading_cache

    def render(self, frame: TactileFrame) -> tuple[ByteImage, FloatImage]:
        """One BGR frame and its true depth map (px, at the output resolution)."""
        marked, depth = self._marked(frame)
        index = int(self._rng.integers(0, len(self._noise_frames)))
        # A held contact with a noise frame it has had before gives the same pixels again: the
        # same (read-only) array is returned, so callers can reuse what they derived from it.
        image = self._noisy.get(index)
        if image is None:
            # Noise, saturation and the byte conversion in one pass, in whole grey levels
            # (int16: half the memory traffic of float32).
            image = np.asarray(cv2.add(marked, self._noise_frames[index], dtype=cv2.CV_8U), np.uint8)
            image.flags.writeable = False
            self._noisy[index] = image
        return image, depth

    def _shaded(self, shading: _Shading) -> FloatImage:
        """The elastomer image of a contact state before markers and noise (float32 BGR grey
        levels + 0.5); other optical models (`vtlog.sim.taxim_render`) replace this."""
        return shading.image

    def _marked(self, frame: TactileFrame) -> tuple[npt.NDArray[np.int16], FloatImage]:
        """The noiseless frame (BGR grey levels as int16, markers drawn) and the depth map of a contact
        state. A held grasp repeats its state frame after frame, so the last one is kept."""
        if self._marked_cache is not None and self._marked_cache[0] == frame:
            return self._marked_cache[1], self._marked_cache[2]
        self._noisy = {}
        shading = self._shading(frame)
        smooth = shading.smooth
        markers = self._markers
        if smooth is not None:
            level, sgx, sgy = _sample_with_gradient(
                smooth, (markers - 0.5 * (SMOOTH_DOWNSAMPLE - 1)) / SMOOTH_DOWNSAMPLE
            )
            level /= max(frame.depth_px, 1e-3)
            # Stuck contact moves as a whole; where it slips, the traction (hence the gel's
            # shear) follows the local pressure, so the rim relaxes first (partial slip).
            stuck = np.clip(4.0 * level, 0.0, 1.0)
            slipping = np.sqrt(np.clip(level, 0.0, 1.0))
            weight = np.where(
                level > 0.02, (1.0 - frame.slip_ratio) * stuck + frame.slip_ratio * slipping, 0.0
            )
            shear = np.array(frame.shear, np.float32) * self.scale
            # Indentation pushes the gel surface (and its markers) outward from the contact
            # (the gradient per full-resolution pixel: quarter-grid slope / 4).
            push = (-2.5 * self.scale / SMOOTH_DOWNSAMPLE) * np.stack([sgx, sgy], axis=1)
            markers = markers + weight[:, None] * shear[None, :] + push
        shaded = self._shaded(shading)
        if not self.markers:
            # Truncated to whole grey levels (the shading carries +0.5, so this rounds).
            marked_levels = shaded.astype(np.int16)
            self._marked_cache = (frame, marked_levels, shading.depth)
            return marked_levels, shading.depth
        # Markers are small dark squares (as printed on real gels), drawn in one fillPoly call
        # at 1/16 px precision and softened by the optics.
        mask = self._mask
        mask.fill(0)
        corners = np.round((markers[:, None, :] + self._square[None, :, :]) * 16).astype(np.int32)
        cv2.fillPoly(mask, list(corners), 255, cv2.LINE_AA, shift=4)
        # Darkening 1 - 0.78 * mask / 255 by table lookup, the same for the three colours.
        dark = cv2.LUT(cv2.GaussianBlur(mask, (3, 3), 0), _DARK_LUT)
        # Rounded to whole grey levels (int16) once per contact state; noise is added per frame.
        # Float multiply, then truncate (the shading carries +0.5): OpenCV's mixed-type multiply
        # straight to int16 is far slower.
        marked_levels = np.asarray(cv2.multiply(shaded, cv2.merge((dark, dark, dark))), np.float32).astype(
            np.int16
        )
        self._marked_cache = (frame, marked_levels, shading.depth)
        return marked_levels, shading.depth


@dataclass(frozen=True)
class _Shading:
    """What a contact state renders to before markers and noise (see GelSightRenderer._shading)."""

    key: tuple[float, tuple[float, float], tuple[float, float]]
    depth: FloatImage
    image: FloatImage
    """The shaded elastomer, float32 BGR (markers and noise not yet applied)."""
    smooth: FloatImage | None
    """Blurred depth at 1/SMOOTH_DOWNSAMPLE resolution (None without contact)."""


def _sample_with_gradient(
    field: FloatImage, points: npt.NDArray[np.floating[Any]]
) -> tuple[FloatImage, FloatImage, FloatImage]:
    """Bilinear value and gradient (per field pixel) of ``field`` at (x, y) ``points`` in its
    pixel-index coordinates, clamped to the interior; the gradient is the bilinear patch's own
    (its slopes between the four neighbours), four gathers in all."""
    h, w = field.shape
    x = np.clip(points[:, 0], 0.0, w - 1.001)
    y = np.clip(points[:, 1], 0.0, h - 1.001)
    x0 = x.astype(np.int32)
    y0 = y.astype(np.int32)
    fx = (x - x0).astype(np.float32)
    fy = (y - y0).astype(np.float32)
    top_left, top_right = field[y0, x0], field[y0, x0 + 1]
    bottom_left, bottom_right = field[y0 + 1, x0], field[y0 + 1, x0 + 1]
    top = top_left + (top_right - top_left) * fx
    bottom = bottom_left + (bottom_right - bottom_left) * fx
    value = top + (bottom - top) * fy
    gx = (top_right - top_left) * (1 - fy) + (bottom_right - bottom_left) * fy
    gy = bottom - top
    return np.asarray(value, np.float32), np.asarray(gx, np.float32), np.asarray(gy, np.float32)


_DARK_LUT = (1.0 - (0.78 / 255.0) * np.arange(256, dtype=np.float32)).astype(np.float32).reshape(1, 256)
"""Marker darkening per (blurred) mask value."""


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
    jittered: FloatImage = pts.astype(np.float32)
    return jittered


NOISE_SIGMA = 2.2
"""Sensor noise, grey levels (normal, rounded to whole levels)."""
NOISE_FRAMES = 4


_NOISE_LUT = np.asarray(np.rint(byte_normal_quantiles(NOISE_SIGMA)), np.int16).reshape(1, 256)
"""Byte -> normal noise in whole grey levels."""


@functools.lru_cache(maxsize=8)
def _sensor_setup(width: int, height: int, setup: int) -> tuple[FloatImage, FloatImage]:
    rng = np.random.default_rng(setup)
    background = _make_background(width, height, rng)
    markers = _make_markers(width, height, rng)
    return background, markers


@functools.lru_cache(maxsize=8)
def _noise_frames(width: int, height: int, setup: int) -> list[npt.NDArray[np.int16]]:
    """The sensor's noise frames in whole grey levels (see render)."""
    rng = np.random.default_rng([setup, 1])
    return [
        np.asarray(cv2.LUT(rng.integers(0, 256, (height, width, 3), dtype=np.uint8), _NOISE_LUT), np.int16)
        for _ in range(NOISE_FRAMES)
    ]


@functools.lru_cache(maxsize=16)
def _texture_factor(family: str, seed: int, width: int, height: int, amplitude: float) -> FloatImage:
    """1 + amplitude * texture over the whole slidable texture (an object's grasps share it)."""
    return np.asarray(1.0 + amplitude * _texture(family, seed, width, height), np.float32)


@functools.lru_cache(maxsize=16)
def _texture(family: str, seed: int, width: int, height: int) -> FloatImage:
    return surface_texture(family, (2 * height, 2 * width), width / 200.0, np.random.default_rng(seed))
