"""GelSight depth from the images: photometric stereo, the field's standard way.

Calibration (`fit_calibration`): presses of a ball of known radius, each with its contact circle
labelled (centre and radius in pixels), against the sensor's no-contact frame. Inside each circle
the gel takes the ball's shape, so the surface gradient at every pixel is known; pixels well
outside the circles are flat. A regression from the colour change (frame minus no-contact frame)
and the pixel's position to the surface gradient (dz/dx, dz/dy) is fitted on them in least
squares: polynomials in the colour change (to COLOUR_DEGREE) times polynomials in the position
(to POSITION_DEGREE), as Taxim models its sensors per pixel position, because a GelSight's lights
colour the same slope differently across the gel. The contact fraction is then chosen on the
same presses (the one whose contact masks best match their circles).

Estimation (`DepthEstimator`): each frame's colour change is mapped to gradients, which a
Poisson solver (Frankot-Chellappa, in the Fourier domain, zero-padded) integrates into a height
map. The contact mask is the connected region around the deepest point deeper than the
calibration's contact fraction of the maximum; the max depth, in GelSight pixels at the frame's
resolution, is the force proxy of the method (design/method.md).

Without a calibration (`uncalibrated_contact`): contact is where the frame's colour differs from
the no-contact frame's by more than a threshold; it gives a mask, no depth, and says so.

Work is done at 1/SCALE of the frame's size (gradients are scale free; heights scale back).
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from vtlog.atomic import write_text_atomic
from vtlog.errors import VtlogError

SCALE = 2
BLUR_SIGMA = 1.0  # px at working size: the sensor's noise, not its detail
COLOUR_DEGREE = 2  # 3 fits the presses closer but ranked held-out depths worse (docs/experiments.md)
POSITION_DEGREE = 2  # the lights vary smoothly across the gel; 3 chased the few presses
RIDGE = 1e-3  # relative to the mean diagonal of the normal equations
FLAT_MARGIN = 1.15  # pixels beyond this many contact radii teach the regression "flat"
FLAT_PER_CONTACT = 3  # flat pixels sampled per contact pixel of a press
CONTACT_FRACTIONS = (0.2, 0.3, 0.4, 0.5)  # candidates, chosen per calibration on its presses
UNCALIBRATED_LEVEL = 12.0  # levels of colour change that count as contact without a calibration
CALIBRATION_FORMAT = "vtlog.gelsight-calibration/2"
# /1 held a colour-only lookup table; its numbers mean nothing to this regression.
OLDER_FORMATS = ("vtlog.gelsight-calibration/1",)


class CalibrationError(VtlogError):
    """A calibration file or calibration data that vtlog cannot use."""


def _working(image: np.ndarray) -> np.ndarray:
    """An RGB frame as float32 at working size, blurred by the sensor's noise."""
    height, width = image.shape[:2]
    small = cv2.resize(
        image.astype(np.float32), (width // SCALE, height // SCALE), interpolation=cv2.INTER_AREA
    )
    return cv2.GaussianBlur(small, (0, 0), BLUR_SIGMA)


def _colour_terms(change: np.ndarray) -> np.ndarray:
    """(N, 3) scaled colour changes -> (N, k) their monomials of degree 1 to COLOUR_DEGREE (no
    constant: no colour change is flat gel wherever it is)."""
    terms = []
    for degree in range(1, COLOUR_DEGREE + 1):
        for channels in itertools.combinations_with_replacement(range(3), degree):
            terms.append(np.prod(change[:, list(channels)], axis=1))
    return np.stack(terms, 1)


def _position_terms(shape: tuple[int, int]) -> np.ndarray:
    """(H*W, m) monomials up to POSITION_DEGREE of each pixel's position, both axes in [-1, 1]
    (so one calibration serves the sensor's frames at any resolution)."""
    rows, cols = np.mgrid[0 : shape[0], 0 : shape[1]].astype(np.float32)
    x = (cols / max(shape[1] - 1, 1) * 2 - 1).ravel()
    y = (rows / max(shape[0] - 1, 1) * 2 - 1).ravel()
    return np.stack(
        [x ** (degree - k) * y**k for degree in range(POSITION_DEGREE + 1) for k in range(degree + 1)], 1
    )


FEATURES = len(_colour_terms(np.zeros((1, 3), np.float32))[0]) * len(_position_terms((1, 1))[0])


def _features(change: np.ndarray, colour_scale: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """(N, 3) colour changes and their (N, m) position terms -> (N, FEATURES) regression inputs."""
    colour = _colour_terms((change / colour_scale).astype(np.float32))
    return np.asarray(colour[:, :, None] * positions[:, None, :]).reshape(len(change), -1)


@dataclass(frozen=True)
class Calibration:
    """A per-sensor regression from colour change and pixel position to surface gradient."""

    colour_scale: tuple[float, float, float]  # colour change read as 1, per channel
    weights: np.ndarray  # (FEATURES, 2): the features' weights for dz/dx and dz/dy
    gradient_limit: float  # the steepest slope of the presses: predictions are clipped to it
    contact_fraction: float  # contact: deeper than this fraction of the max depth
    pixel_mm: float
    ball_radius_mm: float
    frames: int  # presses it was fitted on
    image_size: tuple[int, int] | None = None  # (W, H) of the presses; pixel_mm holds at this size

    def gradients(self, change: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(dz/dx, dz/dy) of every pixel of a working-size colour change (H, W, 3)."""
        shape = (change.shape[0], change.shape[1])
        colour = _colour_terms(change.reshape(-1, 3) / np.asarray(self.colour_scale, np.float32))
        positions = _position_terms(shape)
        # The features' weights summed per position term first: (N, k) @ (k, m * 2), not (N, k * m).
        per_position = (colour @ self.weights.reshape(colour.shape[1], -1).astype(np.float32)).reshape(
            len(colour), positions.shape[1], 2
        )
        slopes = np.clip(
            np.einsum("npc,np->nc", per_position, positions), -self.gradient_limit, self.gradient_limit
        )
        return slopes[:, 0].reshape(shape), slopes[:, 1].reshape(shape)

    def save(self, path: Path) -> None:
        """Write the calibration as JSON (atomically)."""
        document = {
            "format": CALIBRATION_FORMAT,
            "scale": SCALE,
            "colour_degree": COLOUR_DEGREE,
            "position_degree": POSITION_DEGREE,
            "colour_scale": list(self.colour_scale),
            "weights": [[float(v) for v in row] for row in self.weights],
            "gradient_limit": self.gradient_limit,
            "contact_fraction": self.contact_fraction,
            "pixel_mm": self.pixel_mm,
            "ball_radius_mm": self.ball_radius_mm,
            "frames": self.frames,
            **({"image_size": list(self.image_size)} if self.image_size else {}),
        }
        write_text_atomic(path, json.dumps(document) + "\n")

    @staticmethod
    def load(path: Path) -> Calibration:
        """Read a calibration written by `save`; CalibrationError naming the file otherwise."""
        try:
            document: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as err:
            raise CalibrationError(f"cannot read the GelSight calibration: {err}", path=path) from err
        written = document.get("format") if isinstance(document, dict) else None
        if written in OLDER_FORMATS:
            raise CalibrationError(
                f"is a {written} file (a colour-only lookup table) that this version cannot use; "
                "calibrate again (vtlog calibrate gelsight)",
                path=path,
            )
        if written != CALIBRATION_FORMAT:
            raise CalibrationError(
                f"is not a {CALIBRATION_FORMAT} file (vtlog calibrate gelsight)", path=path
            )
        if (document.get("scale"), document.get("colour_degree"), document.get("position_degree")) != (
            SCALE,
            COLOUR_DEGREE,
            POSITION_DEGREE,
        ):
            raise CalibrationError(
                "was written by another version of the estimator; calibrate again", path=path
            )
        try:
            weights = np.array(document["weights"], np.float64)
            scale = tuple(map(float, document["colour_scale"]))
            calibration = Calibration(
                (scale[0], scale[1], scale[2]),
                weights,
                float(document["gradient_limit"]),
                float(document["contact_fraction"]),
                float(document["pixel_mm"]),
                float(document["ball_radius_mm"]),
                int(document["frames"]),
                _image_size(document.get("image_size")),
            )
        except (KeyError, TypeError, ValueError, IndexError) as err:
            raise CalibrationError(f"GelSight calibration field missing or wrong: {err}", path=path) from err
        if weights.shape != (FEATURES, 2) or not np.all(np.isfinite(weights)):
            raise CalibrationError(f"weights must be {FEATURES} finite pairs", path=path)
        if min(calibration.colour_scale) <= 0 or calibration.gradient_limit <= 0:
            raise CalibrationError("colour scale and gradient limit must be positive", path=path)
        return calibration


def _image_size(value: Any) -> tuple[int, int] | None:
    """A calibration file's (W, H) of its presses; None for a file written before it was kept."""
    if value is None:
        return None
    width, height = (int(v) for v in value)
    if width <= 0 or height <= 0:
        raise ValueError(f"image_size {value} is not two positive sizes")
    return width, height


@dataclass(frozen=True)
class Press:
    """One calibration press: the frame and its labelled contact circle (full-size pixels)."""

    image: np.ndarray
    centre_x: float
    centre_y: float
    radius: float


def _ball_gradients(
    shape: tuple[int, int], press: Press, ball_px: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(inside, flat, dz/dx, dz/dy) of a press at working size: the ball's sphere inside the
    contact circle, flat well outside it."""
    rows, cols = np.mgrid[0 : shape[0], 0 : shape[1]].astype(np.float32)
    dx, dy = cols - press.centre_x / SCALE, rows - press.centre_y / SCALE
    distance2 = dx * dx + dy * dy
    radius = press.radius / SCALE
    inside = distance2 < radius * radius
    flat = distance2 > (FLAT_MARGIN * radius) ** 2
    below = np.sqrt(np.maximum(ball_px * ball_px - distance2, 1e-3))
    return inside, flat, np.where(inside, -dx / below, 0.0), np.where(inside, -dy / below, 0.0)


def fit_calibration(
    no_contact: np.ndarray, presses: Sequence[Press], *, ball_radius_mm: float, pixel_mm: float
) -> Calibration:
    """The regression from presses of a ball of `ball_radius_mm` on a sensor of `pixel_mm`."""
    if not presses:
        raise CalibrationError("no calibration presses")
    if ball_radius_mm <= 0 or pixel_mm <= 0:
        raise CalibrationError("ball radius and pixel size must be positive")
    ball_px = ball_radius_mm / pixel_mm / SCALE
    reference = _working(no_contact)
    shape = (reference.shape[0], reference.shape[1])
    positions = _position_terms(shape)
    rng = np.random.default_rng(0)  # which flat pixels are sampled: the same calibration every run
    changes, samples = [], []
    for press in presses:
        if press.image.shape != no_contact.shape:
            raise CalibrationError(f"press is {press.image.shape}, the no-contact frame {no_contact.shape}")
        if press.radius >= ball_radius_mm / pixel_mm:
            raise CalibrationError(
                f"contact radius {press.radius:g} px is not smaller than the ball's "
                f"{ball_radius_mm / pixel_mm:.1f} px: check --ball-radius and --pixel-mm"
            )
        change = _working(press.image) - reference
        inside, flat, grad_x, grad_y = _ball_gradients(shape, press, ball_px)
        contact, outside = np.flatnonzero(inside), np.flatnonzero(flat)
        # Balanced so the flat gel does not drown the few slopes of a small press.
        outside = rng.choice(
            outside, min(len(outside), FLAT_PER_CONTACT * max(len(contact), 1)), replace=False
        )
        used = np.concatenate([contact, outside])
        targets = np.stack([grad_x.ravel()[used], grad_y.ravel()[used]], 1)
        changes.append(change)
        samples.append((change.reshape(-1, 3)[used], used, targets, inside))
    colour_scale = np.maximum(np.percentile(np.abs(np.concatenate([s[0] for s in samples])), 99, axis=0), 1.0)
    normal, moment, steepest = np.zeros((FEATURES, FEATURES)), np.zeros((FEATURES, 2)), 0.0
    for colour, used, targets, _ in samples:
        design = _features(colour, colour_scale.astype(np.float32), positions[used]).astype(np.float64)
        normal += design.T @ design
        moment += design.T @ targets
        steepest = max(steepest, float(np.abs(targets).max(initial=0.0)))
    normal += RIDGE * np.trace(normal) / FEATURES * np.eye(FEATURES)
    scale = (float(colour_scale[0]), float(colour_scale[1]), float(colour_scale[2]))
    draft = Calibration(
        scale,
        np.linalg.solve(normal, moment),
        max(steepest, 1e-3),
        CONTACT_FRACTIONS[0],
        pixel_mm,
        ball_radius_mm,
        len(presses),
    )
    # The contact fraction whose masks best match these presses' circles (their median IoU).
    heights = [_height(draft, change) for change in changes]

    def median_iou(fraction: float) -> float:
        ious = []
        for height, (_, _, _, inside) in zip(heights, samples, strict=True):
            mask = _contact(height, fraction)
            union = int((mask | inside).sum())
            ious.append(int((mask & inside).sum()) / union if union else 0.0)
        return float(np.median(ious))

    return Calibration(
        draft.colour_scale,
        draft.weights,
        draft.gradient_limit,
        max(CONTACT_FRACTIONS, key=median_iou),
        pixel_mm,
        ball_radius_mm,
        len(presses),
        (int(no_contact.shape[1]), int(no_contact.shape[0])),
    )


def integrate_gradients(grad_x: np.ndarray, grad_y: np.ndarray) -> np.ndarray:
    """Height map whose gradient best matches (grad_x, grad_y) in least squares (Frankot-
    Chellappa; zero-padded to twice the size so the solver's periodicity does not wrap)."""
    height, width = grad_x.shape
    padded_x = np.pad(grad_x, ((0, height), (0, width)))
    padded_y = np.pad(grad_y, ((0, height), (0, width)))
    u = np.fft.fftfreq(2 * width) * 2 * np.pi
    v = np.fft.fftfreq(2 * height) * 2 * np.pi
    wu, wv = np.meshgrid(u, v)
    denominator = wu**2 + wv**2
    denominator[0, 0] = 1.0
    spectrum = (-1j * wu * np.fft.fft2(padded_x) - 1j * wv * np.fft.fft2(padded_y)) / denominator
    spectrum[0, 0] = 0.0
    return np.asarray(np.real(np.fft.ifft2(spectrum))[:height, :width])


def _height(calibration: Calibration, change: np.ndarray) -> np.ndarray:
    """The height map (working-size pixels, the frame's median at 0) of a working-size change."""
    height = integrate_gradients(*calibration.gradients(change))
    centred: np.ndarray = height - float(np.median(height))
    return centred


def _contact(height: np.ndarray, fraction: float) -> np.ndarray:
    """The region around the deepest point deeper than `fraction` of it (none if nothing is)."""
    deepest = float(height.max())
    if deepest <= 0:
        return np.zeros_like(height, bool)
    _, labels = cv2.connectedComponents((height > fraction * deepest).astype(np.uint8))
    return np.asarray(labels == labels[np.unravel_index(int(height.argmax()), height.shape)])


@dataclass(frozen=True)
class DepthResult:
    """One frame's depth: the max (GelSight pixels at the frame's size), the contact mask (at
    the frame's size) and whether a calibration produced it."""

    max_depth_px: float | None
    contact: np.ndarray
    calibrated: bool


@dataclass(frozen=True)
class DepthEstimator:
    """Depth of GelSight frames against one no-contact frame."""

    no_contact: np.ndarray  # RGB uint8, the sensor with nothing touching it
    calibration: Calibration | None = None

    def estimate(self, image: np.ndarray) -> DepthResult:
        """Max depth and contact mask of one RGB frame (the no-contact frame's size)."""
        if image.shape != self.no_contact.shape:
            raise VtlogError(f"GelSight frame is {image.shape}, its no-contact frame {self.no_contact.shape}")
        if self.calibration is None:
            return uncalibrated_contact(self.no_contact, image)
        height = _height(self.calibration, _working(image) - _working(self.no_contact))
        mask = _contact(height, self.calibration.contact_fraction)
        full = cv2.resize(
            mask.astype(np.uint8), (image.shape[1], image.shape[0]), interpolation=cv2.INTER_NEAREST
        ).astype(bool)
        return DepthResult(max(float(height.max()), 0.0) * SCALE, full, True)


def uncalibrated_contact(no_contact: np.ndarray, image: np.ndarray) -> DepthResult:
    """Contact where any colour channel differs from the no-contact frame by UNCALIBRATED_LEVEL
    (a GelSight's lights colour a press more than they brighten it); no depth (uncalibrated)."""
    change = np.abs(image.astype(np.float32) - no_contact.astype(np.float32)).max(axis=2)
    change = cv2.GaussianBlur(change, (0, 0), 2.0)
    opened = cv2.morphologyEx(
        (change > UNCALIBRATED_LEVEL).astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8)
    )
    return DepthResult(None, opened.astype(bool), False)


def presses_from_datapack(path: Path) -> tuple[np.ndarray, list[Press]]:
    """The no-contact frame and presses of a calibration pack in Taxim's dataPack.npz layout
    (`f0`, `imgs`, `touch_center` (x, y), `touch_radius`, pixels; the frames as recorded)."""
    try:
        with np.load(path, allow_pickle=False) as pack:
            no_contact = np.asarray(pack["f0"])
            images, centres, radii = pack["imgs"], pack["touch_center"], pack["touch_radius"]
    except (OSError, ValueError, KeyError) as err:
        raise CalibrationError(
            f"not a calibration pack (needs f0, imgs, touch_center, touch_radius): {err}", path=path
        ) from err
    if images.ndim != 4 or len(images) != len(centres) or len(images) != len(radii):
        raise CalibrationError("imgs, touch_center and touch_radius must have one entry per press", path=path)
    presses = [
        Press(np.asarray(images[i]), float(centres[i][0]), float(centres[i][1]), float(radii[i]))
        for i in range(len(images))
    ]
    return no_contact, presses


def spearman(a: Sequence[float], b: Sequence[float]) -> float:
    """Spearman rank correlation, ties ranked by their mean rank."""

    def ranks(values: Sequence[float]) -> np.ndarray:
        array = np.asarray(values, np.float64)
        order = np.argsort(array, kind="mergesort")
        result = np.empty(len(array))
        result[order] = np.arange(len(array))
        for value in np.unique(array):
            same = array == value
            result[same] = result[same].mean()
        return result

    return float(np.corrcoef(ranks(a), ranks(b))[0, 1])


@dataclass(frozen=True)
class HeldOutCheck:
    """How a calibration fitted on some presses does on the others."""

    fitted: int
    held_out: int
    median_iou: float  # contact mask found against the labelled circle
    spearman: float  # estimated max depth against the labelled contact radius


def held_out_check(
    no_contact: np.ndarray, presses: Sequence[Press], *, ball_radius_mm: float, pixel_mm: float
) -> HeldOutCheck:
    """Fit on the even presses, score the odd ones."""
    fitted, held = list(presses[0::2]), list(presses[1::2])
    if len(held) < 2:
        raise CalibrationError("a held-out check needs at least 4 presses")
    estimator = DepthEstimator(
        no_contact, fit_calibration(no_contact, fitted, ball_radius_mm=ball_radius_mm, pixel_mm=pixel_mm)
    )
    rows, cols = np.mgrid[0 : no_contact.shape[0], 0 : no_contact.shape[1]]
    ious, depths = [], []
    for press in held:
        result = estimator.estimate(press.image)
        circle = (cols - press.centre_x) ** 2 + (rows - press.centre_y) ** 2 < press.radius**2
        union = int((result.contact | circle).sum())
        ious.append(int((result.contact & circle).sum()) / union if union else 0.0)
        depths.append(result.max_depth_px or 0.0)
    return HeldOutCheck(
        len(fitted), len(held), float(np.median(ious)), spearman(depths, [p.radius for p in held])
    )
