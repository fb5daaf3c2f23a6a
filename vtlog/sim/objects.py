"""The physical model of the simulator: object classes, per-instance variation and grasp limits.

Model (one fingertip carries the GelSight elastomer, the other is rigid):

* The gel and the object are two Hertz contacts in series. With a closure ``u`` (mm) of the
  gripper beyond first contact, the gel is compressed by ``delta_g`` and the object by
  ``delta_o`` with ``u = delta_g + delta_o`` and the same force on both::

      F = K_GEL * delta_g**1.5 = k_obj * delta_o**1.5,   k_obj = 4/3 * E * sqrt(R)

  hence ``delta_g = u * r / (1 + r)`` with ``r = (k_obj / K_GEL) ** (2/3)``. Stiff objects
  (large ``r``) push the gel in fast, soft ones take up most of the closure themselves:
  the pinch dynamics reveal stiffness.
* The GelSight max depth (px) is ``PX_PER_MM_GEL * delta_g``; the force at a depth ``t``
  is therefore object-independent, ``F(t) = K_GEL * (t / PX_PER_MM_GEL) ** 1.5``.
* A grasp at threshold ``t`` slips when two-finger friction cannot carry the lifted
  weight with a dynamic margin, ``2 * mu * F(t) < LIFT_MARGIN * m * g``: the **slip
  limit** is the depth of ``F_slip = LIFT_MARGIN * m * g / (2 * mu)``.
* It damages the object when the object's own compression exceeds its bruise limit
  ``delta_damage`` (mm): the **damage limit** is ``PX_PER_MM_GEL * r * delta_damage``.
  Rigid objects never damage (limit ``None``).
* Between the two the grasp is safe: ``[slip_limit, damage_limit]`` is the instance's true
  safe interval (ground truth).

A class is a distribution: its nominal stiffness, mass, friction, size, colour and texture
are varied per instance (log-normal spreads, a ripeness in [0, 1] that softens fruit and
lowers its bruise limit, mass scaling with volume, placement jitter in the camera). The
nominal values of the fruits are chosen so that the class's threshold grid (method.md:
apple 4..16 step 1, orange 4.0..10.0 step 0.5, banana 3.0..6.5 step 0.5) puts the
nominal slip limit near its first third and the damage limit near its second third, which
balances the three outcomes as in the paper.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np

from vtlog.episode.contract import FRUIT_CLASSES
from vtlog.sim.errors import SimulatorError

K_GEL = 8.0
"""Hertz constant of the GelSight elastomer, N / mm**1.5."""
PX_PER_MM_GEL = 10.0
"""Depth-map units: GelSight depth pixels per millimetre of gel compression."""
LIFT_MARGIN = 3.0
"""Grip force margin over the static weight that a lift needs (acceleration, torque)."""
GRAVITY = 9.81
RIGID_STIFFNESS_MPA = 2000.0

ShapeName = Literal["sphere", "ellipsoid", "elongated", "box", "bottle", "can", "cup"]
Category = Literal["fruit", "rigid"]


@dataclass(frozen=True)
class ThresholdGrid:
    """The candidate force thresholds (GelSight max depth, px) of a class."""

    start: float
    stop: float
    step: float

    def values(self) -> list[float]:
        """All candidates from start to stop inclusive."""
        count = round((self.stop - self.start) / self.step) + 1
        return [round(self.start + i * self.step, 4) for i in range(count)]


@dataclass(frozen=True)
class ObjectClass:
    """A class of objects: the nominal values and spreads its instances are drawn from."""

    name: str
    category: Category
    shape: ShapeName
    stiffness_mpa: float
    mass_kg: float
    friction: float
    size_mm: tuple[float, float, float]
    """Width (across the fingers), height (in the camera), depth."""
    curvature_mm: float
    """Local radius of curvature at the contact (Hertz R)."""
    damage_mm: float | None
    """Object compression at which it bruises; None for rigid objects."""
    colour_bgr: tuple[int, int, int]
    texture: str
    """Surface texture family: smooth, dimpled, waxy, hairy, ridged, speckled, printed."""
    texture_amplitude: float
    grid: ThresholdGrid
    class_index: int | None = None
    """Index used by the reference fruit classifier (apple 0 ... tomato 4), else None."""
    spread: float = 0.12
    """Relative log-normal spread of stiffness, friction and size."""


def _fruit(
    name: str,
    shape: ShapeName,
    stiffness: float,
    mass: float,
    friction: float,
    size: tuple[float, float, float],
    curvature: float,
    damage: float,
    colour: tuple[int, int, int],
    texture: str,
    amplitude: float,
    grid: tuple[float, float, float],
    index: int | None,
) -> ObjectClass:
    return ObjectClass(
        name=name,
        category="fruit",
        shape=shape,
        stiffness_mpa=stiffness,
        mass_kg=mass,
        friction=friction,
        size_mm=size,
        curvature_mm=curvature,
        damage_mm=damage,
        colour_bgr=colour,
        texture=texture,
        texture_amplitude=amplitude,
        grid=ThresholdGrid(*grid),
        class_index=index,
    )


def _rigid(
    name: str,
    shape: ShapeName,
    mass: float,
    friction: float,
    size: tuple[float, float, float],
    curvature: float,
    colour: tuple[int, int, int],
    texture: str,
) -> ObjectClass:
    return ObjectClass(
        name=name,
        category="rigid",
        shape=shape,
        stiffness_mpa=RIGID_STIFFNESS_MPA,
        mass_kg=mass,
        friction=friction,
        size_mm=size,
        curvature_mm=curvature,
        damage_mm=None,
        colour_bgr=colour,
        texture=texture,
        texture_amplitude=0.04,
        grid=ThresholdGrid(4.0, 16.0, 1.0),
        spread=0.2,
    )


# Nominal values: mass/friction put the slip limit at the grid's first third, stiffness and
# bruise compression put the damage limit at its second third (see the module docstring).
CATALOGUE: dict[str, ObjectClass] = {
    c.name: c
    for c in (
        _fruit(
            "apple",
            "sphere",
            3.0,
            0.20,
            0.51,
            (76, 72, 76),
            38,
            0.56,
            (40, 40, 190),
            "speckled",
            0.05,
            (4, 16, 1),
            0,
        ),
        _fruit(
            "lemon",
            "ellipsoid",
            2.0,
            0.12,
            0.36,
            (58, 70, 58),
            29,
            0.73,
            (40, 205, 235),
            "dimpled",
            0.08,
            (4, 14, 1),
            1,
        ),
        _fruit(
            "orange",
            "sphere",
            0.5,
            0.18,
            0.71,
            (76, 74, 76),
            38,
            1.27,
            (30, 130, 245),
            "dimpled",
            0.12,
            (4, 10, 0.5),
            2,
        ),
        _fruit(
            "plum",
            "ellipsoid",
            1.2,
            0.08,
            0.27,
            (48, 52, 48),
            24,
            0.93,
            (90, 30, 90),
            "waxy",
            0.03,
            (4, 12, 0.5),
            3,
        ),
        _fruit(
            "tomato",
            "sphere",
            0.8,
            0.12,
            0.44,
            (64, 56, 64),
            32,
            1.05,
            (35, 45, 215),
            "smooth",
            0.03,
            (4, 11, 0.5),
            4,
        ),
        _fruit(
            "kiwi",
            "ellipsoid",
            1.0,
            0.09,
            0.36,
            (54, 68, 54),
            27,
            0.92,
            (45, 90, 120),
            "hairy",
            0.14,
            (4, 10, 0.5),
            None,
        ),
        _fruit(
            "banana",
            "elongated",
            0.6,
            0.10,
            0.72,
            (36, 150, 36),
            18,
            0.93,
            (50, 200, 230),
            "ridged",
            0.10,
            (3, 6.5, 0.5),
            None,
        ),
        _rigid("box", "box", 0.25, 0.45, (70, 110, 60), 400, (90, 140, 200), "printed"),
        _rigid("bottle", "bottle", 0.35, 0.40, (66, 180, 66), 33, (160, 120, 60), "smooth"),
        _rigid("can", "can", 0.30, 0.35, (66, 122, 66), 33, (70, 70, 200), "printed"),
        _rigid("cup", "cup", 0.15, 0.50, (80, 95, 80), 40, (220, 220, 225), "smooth"),
    )
}

FRUITS = FRUIT_CLASSES
"""The six fruits of the paper's grasping dataset (banana is a separate dataset)."""
RIGID = ("box", "bottle", "can", "cup")
"""Everyday rigid objects for slip detection."""


def object_class(name: str) -> ObjectClass:
    """The catalogue entry of ``name``; raises SimulatorError naming the known classes."""
    try:
        return CATALOGUE[name]
    except KeyError:
        known = ", ".join(CATALOGUE)
        raise SimulatorError(f"unknown object class {name!r}; known classes: {known}") from None


def stiffness_ratio(stiffness_mpa: float, curvature_mm: float) -> float:
    """r = (k_obj / K_GEL) ** (2/3) of an object (Hertz, see the module docstring): how much more
    the gel is compressed than the object by the same force."""
    k_obj = 4.0 / 3.0 * stiffness_mpa * math.sqrt(curvature_mm)
    return float((k_obj / K_GEL) ** (2.0 / 3.0))


def depth_at_force(force_n: float) -> float:
    """GelSight max depth (px) at a normal force, independent of the object."""
    return float(PX_PER_MM_GEL * (max(force_n, 0.0) / K_GEL) ** (2.0 / 3.0))


def force_at_depth(depth_px: float | np.ndarray) -> Any:
    """Normal force (N) at a GelSight max depth (px)."""
    return K_GEL * (np.maximum(depth_px, 0.0) / PX_PER_MM_GEL) ** 1.5


@dataclass(frozen=True)
class ObjectInstance:
    """One physical object: the drawn parameters, the derived limits and camera placement."""

    class_name: str
    category: Category
    shape: ShapeName
    stiffness_mpa: float
    mass_kg: float
    friction: float
    size_mm: tuple[float, float, float]
    curvature_mm: float
    damage_mm: float | None
    colour_bgr: tuple[int, int, int]
    texture: str
    texture_amplitude: float
    ripeness: float
    placement_jitter_mm: tuple[float, float]
    tilt_deg: float
    texture_seed: int
    grid: tuple[float, ...] = ()

    @property
    def gel_share(self) -> float:
        """Fraction of the gripper closure taken by the gel, r / (1 + r)."""
        ratio = self.stiffness_ratio
        return ratio / (1.0 + ratio)

    @property
    def stiffness_ratio(self) -> float:
        """r = (k_obj / K_GEL) ** (2/3): compression ratio gel / object."""
        return stiffness_ratio(self.stiffness_mpa, self.curvature_mm)

    @property
    def slip_limit(self) -> float:
        """Lowest threshold (px) whose grip force carries the object in a lift."""
        return depth_at_force(LIFT_MARGIN * self.mass_kg * GRAVITY / (2.0 * self.friction))

    @property
    def damage_limit(self) -> float | None:
        """Highest threshold (px) that does not bruise the object; None when it cannot."""
        if self.damage_mm is None:
            return None
        return PX_PER_MM_GEL * self.stiffness_ratio * self.damage_mm

    @property
    def safe_interval(self) -> tuple[float, float | None]:
        """The true safe interval [slip_limit, damage_limit] (upper None: unbounded)."""
        return (self.slip_limit, self.damage_limit)

    def outcome(self, threshold: float) -> int:
        """Grasp outcome at a threshold: 0 slip, 1 safe, 2 damage."""
        if threshold < self.slip_limit:
            return 0
        damage = self.damage_limit
        if damage is not None and threshold > damage:
            return 2
        return 1

    def object_compression_mm(self, gel_depth_px: float | np.ndarray) -> Any:
        """Compression of the object itself when the gel is at a depth (px)."""
        return np.asarray(gel_depth_px) / PX_PER_MM_GEL / self.stiffness_ratio

    def gel_depth_px(self, closure_mm: float | np.ndarray) -> Any:
        """Gel max depth (px) for a gripper closure beyond first contact (mm)."""
        return PX_PER_MM_GEL * self.gel_share * np.maximum(closure_mm, 0.0)

    def to_json(self) -> dict[str, Any]:
        """Latent parameters and limits as a JSON-ready dict (ground truth)."""
        record = asdict(self)
        record.pop("grid")
        record["stiffness_ratio"] = self.stiffness_ratio
        record["slip_limit"] = self.slip_limit
        record["damage_limit"] = self.damage_limit
        return record


def draw_instance(cls: ObjectClass, rng: np.random.Generator) -> ObjectInstance:
    """Draw one instance of a class (parameters vary around the class's nominal values)."""

    def lognormal(nominal: float, spread: float) -> float:
        return float(nominal * math.exp(rng.normal(0.0, spread)))

    ripeness = float(rng.uniform(0.0, 1.0)) if cls.category == "fruit" else 0.0
    # Riper fruit is softer and bruises earlier; the 0.5 centre keeps the class nominal.
    ripe_factor = 1.0 - 0.35 * (ripeness - 0.5)
    scale = lognormal(1.0, cls.spread * 0.5)
    size = (cls.size_mm[0] * scale, cls.size_mm[1] * scale, cls.size_mm[2] * scale)
    stiffness = lognormal(cls.stiffness_mpa, cls.spread) * (ripe_factor if cls.category == "fruit" else 1.0)
    # Mass scales with volume; rigid containers vary in fill.
    mass = (
        cls.mass_kg * scale**3 * (lognormal(1.0, 0.08) if cls.category == "fruit" else rng.uniform(0.5, 1.6))
    )
    friction = min(lognormal(cls.friction, cls.spread), 1.5)
    damage = None if cls.damage_mm is None else lognormal(cls.damage_mm, cls.spread * 0.7) * ripe_factor
    colour = tuple(int(np.clip(c + rng.normal(0.0, 14.0), 0, 255)) for c in cls.colour_bgr)
    return ObjectInstance(
        class_name=cls.name,
        category=cls.category,
        shape=cls.shape,
        stiffness_mpa=stiffness,
        mass_kg=float(mass),
        friction=friction,
        size_mm=size,
        curvature_mm=cls.curvature_mm * scale,
        damage_mm=damage,
        colour_bgr=(colour[0], colour[1], colour[2]),
        texture=cls.texture,
        texture_amplitude=cls.texture_amplitude,
        ripeness=ripeness,
        placement_jitter_mm=(float(rng.normal(0.0, 4.0)), float(rng.normal(0.0, 3.0))),
        tilt_deg=float(rng.normal(0.0, 4.0)),
        texture_seed=int(rng.integers(0, 2**31 - 1)),
        grid=tuple(cls.grid.values()),
    )
