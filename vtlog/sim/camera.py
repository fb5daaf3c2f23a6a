"""Camera renderer (RealSense colour 640x480 and aligned depth): object between gripper fingers.

Per episode (precomputed): the backdrop (dark studio backdrop with a table edge, or the
light wall of the Li et al. setup), the object sprite (shape mask, Lambert shading with a
highlight, class colour and texture) with its depth relief, and a noise pool. Per frame:
the sprite is squeezed horizontally by the object's compression (visible on soft fruit),
pasted at its place, and the two fingers are drawn at the current opening (the left one
carries the glowing GelSight pad). cv2 blits only, no per-pixel Python.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
import numpy.typing as npt

from vtlog.sim.objects import ObjectInstance
from vtlog.sim.textures import byte_normal_quantiles, surface_texture
from vtlog.sim.writer import CAMERA_SIZE

ByteImage = npt.NDArray[np.uint8]
FloatImage = npt.NDArray[np.float32]
DepthImage = npt.NDArray[np.uint16]

WIDTH, HEIGHT = CAMERA_SIZE
PX_PER_MM = 2.6
"""Camera pixels per millimetre at the object's distance."""
OBJECT_DISTANCE_MM = 420.0
SQUEEZE_GAIN = 4.0
"""Exaggeration of the object's compression in the image (a camera sees the bulge, too)."""
RIPE_BLOTCH_ONSET = 0.6
"""Ripeness above which a fruit shows darker blotches (below it a riper fruit looks no different)."""
Backdrop = Literal["dark", "light"]


@dataclass(frozen=True)
class CameraFrame:
    """The scene state that the renderer turns into one camera frame."""

    opening_mm: float
    """Gripper opening (distance between the finger pads)."""
    squeeze_mm: float
    """Compression of the object across the fingers."""
    object_shift_mm: tuple[float, float]
    """Object displacement from its rest place (x right, y down)."""
    gripper_shift_mm: float
    """Vertical displacement of the fingers (slide, lift; positive = down)."""


class CameraRenderer:
    """Renders the camera frames of one episode."""

    def __init__(
        self,
        instance: ObjectInstance,
        rng: np.random.Generator,
        backdrop: Backdrop = "dark",
        setup_seed: int | None = None,
    ):
        self.instance = instance
        self.backdrop = backdrop
        # The setup (backdrop, noise) belongs to a session, the sprite to the object: both are
        # cached per process, keyed by seeds, so reuse never changes a pixel.
        setup = int(rng.integers(0, 2**31 - 1)) if setup_seed is None else setup_seed
        self._noisy_backdrops, self._noise = _camera_setup(backdrop, setup)
        self._sprite, self._mask, self._relief = _sprite(instance)
        self._squeezed: tuple[tuple[int, int], ByteImage, ByteImage] | None = None
        jitter = instance.placement_jitter_mm
        self._centre = (WIDTH / 2 + jitter[0] * PX_PER_MM, HEIGHT * 0.5 + jitter[1] * PX_PER_MM)
        self._rng = rng
        self._finger_colour = (95, 96, 102) if backdrop == "dark" else (38, 36, 36)
        self._finger_edge = tuple(c + 40 for c in self._finger_colour)
        self._finger_y = self._centre[1] + float(rng.normal(0.0, 4.0))

    def _object_rect(self, frame: CameraFrame) -> tuple[int, int, int, int, int]:
        squeeze = max(0.0, frame.squeeze_mm) * SQUEEZE_GAIN
        sh, sw = self._mask.shape
        width = max(round(sw * max(1.0 - squeeze / self.instance.size_mm[0], 0.5)), 4)
        height = round(sh * (1.0 + 0.3 * squeeze / self.instance.size_mm[0]))
        cx = self._centre[0] + frame.object_shift_mm[0] * PX_PER_MM
        cy = self._centre[1] + frame.object_shift_mm[1] * PX_PER_MM
        return round(cx - width / 2), round(cy - height / 2), width, height, sw

    def _paste(
        self,
        canvas: npt.NDArray[np.uint8] | npt.NDArray[np.uint16],
        sprite: npt.NDArray[np.uint8] | npt.NDArray[np.uint16],
        mask: ByteImage,
        x0: int,
        y0: int,
    ) -> None:
        h, w = mask.shape
        x1, y1 = max(x0, 0), max(y0, 0)
        x2, y2 = min(x0 + w, canvas.shape[1]), min(y0 + h, canvas.shape[0])
        if x2 <= x1 or y2 <= y1:
            return
        roi = canvas[y1:y2, x1:x2]
        cv2.copyTo(
            sprite[y1 - y0 : y2 - y0, x1 - x0 : x2 - x0], mask[y1 - y0 : y2 - y0, x1 - x0 : x2 - x0], roi
        )

    def _finger_polygons(self, frame: CameraFrame) -> list[tuple[npt.NDArray[np.int32], bool]]:
        cx = self._centre[0]
        half = frame.opening_mm / 2.0 * PX_PER_MM
        pad_h = 30.0 * PX_PER_MM
        fy = self._finger_y + frame.gripper_shift_mm * PX_PER_MM
        polys: list[tuple[npt.NDArray[np.int32], bool]] = []
        for side in (-1, 1):
            inner = cx + side * half
            outer = inner + side * 7.0 * PX_PER_MM
            arm = outer + side * 60.0
            body = np.array(
                [
                    [inner, fy - pad_h / 2],
                    [outer, fy - pad_h / 2 - 10],
                    [arm, fy + pad_h / 2 + 40],
                    [arm + side * 30, HEIGHT + 5],
                    [outer + side * 5, HEIGHT + 5],
                    [inner, fy + pad_h / 2],
                ],
                np.float32,
            )
            polys.append((np.round(body).astype(np.int32), side < 0))
        return polys

    def draw_noise(self) -> int:
        """The noise field of the next frame, drawn as `render` draws it (for rendering later)."""
        return int(self._rng.integers(0, 2))

    def render(self, frame: CameraFrame, out: ByteImage | None = None, noise: int | None = None) -> ByteImage:
        """One BGR 640x480 frame (into ``out``, a reused 480x640x3 buffer, if given); ``noise``:
        a field from `draw_noise`, else one is drawn now."""
        k = self.draw_noise() if noise is None else noise
        # The frame starts as a copy of the backdrop with noise k already added (precomputed
        # per session: a memcpy instead of a saturating add over 640x480x3).
        if out is None:
            img = self._noisy_backdrops[k].copy()
        else:
            img = out
            np.copyto(img, self._noisy_backdrops[k])
        x0, y0, width, height, sw = self._object_rect(frame)
        if width != sw or height != self._mask.shape[0]:
            # The squeezed sprite is kept for the next frame: within a hold the squeeze is constant.
            if self._squeezed is None or self._squeezed[0] != (width, height):
                sprite = np.asarray(
                    cv2.resize(self._sprite, (width, height), interpolation=cv2.INTER_LINEAR), np.uint8
                )
                mask = np.asarray(
                    cv2.resize(self._mask, (width, height), interpolation=cv2.INTER_NEAREST), np.uint8
                )
                self._squeezed = ((width, height), sprite, mask)
            _, sprite, mask = self._squeezed
        else:
            sprite, mask = self._sprite, self._mask
        self._paste(img, sprite, mask, x0, y0)
        half = frame.opening_mm / 2.0 * PX_PER_MM
        fy = self._finger_y + frame.gripper_shift_mm * PX_PER_MM
        pad_h = 30.0 * PX_PER_MM
        for poly, is_gel in self._finger_polygons(frame):
            cv2.fillConvexPoly(img, poly, self._finger_colour, cv2.LINE_AA)
            cv2.polylines(img, [poly], True, self._finger_edge, 1, cv2.LINE_AA)
            side = -1 if is_gel else 1
            inner = self._centre[0] + side * half
            pad = (round(inner + side * 5.0 * PX_PER_MM), round(fy - pad_h / 2))
            corner = (round(inner), round(fy + pad_h / 2))
            # The GelSight pad glows with its LEDs; the opposite pad is plain rubber.
            pad_colour = (200, 190, 40) if is_gel else (70, 70, 74)
            cv2.rectangle(img, pad, corner, pad_colour, -1)
            if is_gel:
                cv2.rectangle(img, pad, corner, (120, 255, 120), 2)
        cv2.subtract(img, self._noise[1 - k], dst=img)
        return img

    def render_depth(self, frame: CameraFrame) -> DepthImage:
        """Aligned depth (mm, uint16) of the same scene: backdrop, object relief, fingers."""
        far = 700 if self.backdrop == "dark" else 650
        depth = np.full((HEIGHT, WIDTH), far, np.uint16)
        depth[int(HEIGHT * 0.82) :] = 560
        x0, y0, width, height, _ = self._object_rect(frame)
        relief = cv2.resize(self._relief, (width, height), interpolation=cv2.INTER_LINEAR)
        obj = np.clip(OBJECT_DISTANCE_MM - relief, 1, 65535).astype(np.uint16)
        mask = np.asarray(cv2.resize(self._mask, (width, height), interpolation=cv2.INTER_NEAREST), np.uint8)
        self._paste(depth, obj, mask, x0, y0)
        for poly, _ in self._finger_polygons(frame):
            cv2.fillConvexPoly(depth, poly, (int(OBJECT_DISTANCE_MM - 30),))
        return depth


def _make_background(backdrop: Backdrop, rng: np.random.Generator) -> ByteImage:
    # Everything but the table edge is smooth (a gentle shading and low-frequency grain), so
    # it is computed on a quarter-size grid and upscaled once (docs/simulator.md).
    quarter_w, quarter_h = WIDTH // 4, HEIGHT // 4
    # The full-size coordinates of the quarter grid's pixel centres (as the upscale reads them).
    u = (((np.arange(quarter_w, dtype=np.float32) + 0.5) * 4 - 0.5) / WIDTH - 0.5)[None, :]
    v = (((np.arange(quarter_h, dtype=np.float32) + 0.5) * 4 - 0.5) / HEIGHT - 0.5)[:, None]
    if backdrop == "dark":
        tone = 26.0 + float(rng.normal(0.0, 3.0))
        base = tone * (1.0 - 0.6 * (u**2 + v**2)) + 6.0 * v
        offsets = (4.0, 0.0, 0.0)  # a cool studio tint
    else:
        tone = 222.0 + float(rng.normal(0.0, 4.0))
        base = tone - 30.0 * (u + 0.5) * (v + 0.5) - 25.0 * (u**2 + v**2)
        offsets = (0.0, 0.0, -6.0)
    table_start = HEIGHT * (0.82 + 0.02 * float(rng.normal())) if backdrop == "dark" else None
    base = np.asarray(base + 2.0 * surface_texture("smooth", (quarter_h, quarter_w), 0.25, rng), np.float32)
    quarter = cv2.merge([np.maximum(base + np.float32(offset), 0.0) for offset in offsets])
    image = np.asarray(cv2.resize(quarter, (WIDTH, HEIGHT), interpolation=cv2.INTER_LINEAR), np.float32)
    if table_start is not None:
        # The table's edge is sharp: blended in at full size.
        table = slice(int(np.floor(table_start)) + 1, HEIGHT)
        image[table] = image[table] * 0.6 + np.array([0.4 * c for c in (60.0, 66.0, 72.0)], np.float32)
    # Saturating, rounding conversion to bytes.
    return np.asarray(cv2.convertScaleAbs(image), np.uint8)


def _make_sprite(inst: ObjectInstance) -> tuple[ByteImage, ByteImage, FloatImage]:
    rng = np.random.default_rng(inst.texture_seed + 2)
    w = max(round(inst.size_mm[0] * PX_PER_MM), 8)
    h = max(round(inst.size_mm[1] * PX_PER_MM), 8)
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    u = (xs + 0.5) / w * 2 - 1
    v = (ys + 0.5) / h * 2 - 1
    shape = inst.shape
    if shape in ("sphere", "ellipsoid"):
        inside = u * u + v * v <= 1.0
        nz = np.sqrt(np.clip(1.0 - u * u - v * v, 0.0, 1.0))
        nx, ny = u, v
    elif shape == "elongated":
        # Banana: curved, tapering band; centre line bends with the square of the length.
        bend = 0.55 * (v * v - 0.35)
        half = 0.5 * (1.0 - v**8) + 0.02
        uu = (u - bend) / half
        inside = (np.abs(uu) <= 1.0) & (np.abs(v) < 0.98)
        nz = np.sqrt(np.clip(1.0 - uu * uu, 0.0, 1.0))
        nx, ny = uu, 0.2 * v
    elif shape == "bottle":
        neck = np.where(v < -0.45, 0.35 + 0.65 * np.clip((v + 0.75) / 0.3, 0.0, 1.0), 1.0)
        uu = u / neck
        inside = (np.abs(uu) <= 1.0) & (v > -1.0)
        nz = np.sqrt(np.clip(1.0 - uu * uu, 0.0, 1.0))
        nx, ny = uu, np.zeros_like(v)
    elif shape == "cup":
        taper = 0.82 + 0.18 * (1 - v) / 2
        uu = u / taper
        inside = np.abs(uu) <= 1.0
        nz = np.sqrt(np.clip(1.0 - uu * uu, 0.0, 1.0))
        nx, ny = uu, np.zeros_like(v)
    elif shape == "can":
        inside = (np.abs(u) <= 1.0) & (np.abs(v) <= 1.0)
        nz = np.sqrt(np.clip(1.0 - u * u, 0.0, 1.0))
        nx, ny = u, np.zeros_like(v)
    else:  # box: a face towards the camera, a lit top strip
        inside = (np.abs(u) <= 1.0) & (np.abs(v) <= 1.0)
        nz = np.where(v < -0.85, 0.6, 0.9).astype(np.float32)
        nx, ny = np.zeros_like(u), np.where(v < -0.85, -0.8, 0.0).astype(np.float32)
    # Light from the upper left and a little from the camera.
    light = np.array([-0.4, -0.5, 0.77], np.float32)
    lambert = np.clip(nx * light[0] + ny * light[1] + nz * light[2], 0.0, 1.0)
    shade = 0.3 + 0.75 * lambert
    texture = surface_texture(inst.texture, (h, w), 2.0, np.random.default_rng(inst.texture_seed + 1))
    amp = 0.06 if inst.texture != "printed" else 0.1
    colour = np.array(inst.colour_bgr, np.float32)
    img = colour[None, None, :] * (shade * (1.0 + amp * texture))[..., None]
    if inst.category == "fruit" and inst.ripeness > RIPE_BLOTCH_ONSET:
        # Riper fruit shows darker blotches.
        blot = np.clip(surface_texture("smooth", (h, w), 6.0, rng), 0.0, None)
        img *= (1.0 - 0.12 * (inst.ripeness - RIPE_BLOTCH_ONSET) * blot)[..., None]
    spec = np.exp(-((nx + 0.35) ** 2 + (ny + 0.45) ** 2) / 0.03) * (nz > 0.2)
    gloss = 0.15 if inst.texture in ("hairy", "dimpled") else 0.55
    img += (255.0 * gloss * spec)[..., None]
    relief = (inst.size_mm[2] / 2.0) * nz.astype(np.float32)
    mask = inside.astype(np.uint8) * 255
    return np.clip(img, 0, 255).astype(np.uint8), mask, relief


def _noise_luts(sigma: float) -> tuple[ByteImage, ByteImage]:
    quantiles = byte_normal_quantiles(sigma)
    positive = np.clip(quantiles, 0, 255).astype(np.uint8)
    negative = np.clip(-quantiles, 0, 255).astype(np.uint8)
    return positive.reshape(1, 256), negative.reshape(1, 256)


_NOISE_POSITIVE_LUT, _NOISE_NEGATIVE_LUT = _noise_luts(1.3)


@functools.lru_cache(maxsize=8)
def _camera_setup(
    backdrop: Backdrop, setup: int
) -> tuple[tuple[ByteImage, ByteImage], tuple[ByteImage, ByteImage]]:
    """The backdrop plus noise field k (k = 0, 1), and the noise fields (positive, negative)."""
    rng = np.random.default_rng(setup)
    background = _make_background(backdrop, rng)
    # One noise field per session, N(0, 1.3) truncated to whole grey levels, split into its
    # positive and negative parts; odd frames use its negation (cheap, still flickers).
    # Drawn as uniform bytes mapped through the normal quantiles: 10x cheaper than normals.
    uniform = rng.integers(0, 256, (HEIGHT, WIDTH, 3), dtype=np.uint8)
    pos = np.asarray(cv2.LUT(uniform, _NOISE_POSITIVE_LUT), np.uint8)
    neg = np.asarray(cv2.LUT(uniform, _NOISE_NEGATIVE_LUT), np.uint8)
    noisy = (np.asarray(cv2.add(background, pos), np.uint8), np.asarray(cv2.add(background, neg), np.uint8))
    return noisy, (pos, neg)


@functools.lru_cache(maxsize=16)
def _sprite(inst: ObjectInstance) -> tuple[ByteImage, ByteImage, FloatImage]:
    return _make_sprite(inst)
