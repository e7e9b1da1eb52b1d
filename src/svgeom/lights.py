"""Lights: ``Light`` (point, directional, spot) and the homogeneous algebra every formula shares.

A light's geometry is a homogeneous 4-vector: a point or spot light is ``(x, y, z, 1)``, a directional light
``(dx, dy, dz, 0)`` pointing *toward* the light. Keeping one representation lets every formula (facing,
extrusion, ground truth, the shaders, the file) treat all kinds with the same algebra: a point at infinity is
just ``w = 0``. ``Light`` adds what the vector cannot say — a spot's cone, colour, intensity, range, name —
and is what the modules pass around; the numeric leaf functions (kernels, exact arithmetic, ray casting)
take ``Light.homogeneous`` or any 4-vector (``as_vector``).

A spot light is its point light restricted to a cone (KHR_lights_punctual): it lights a point p only where
the angle between its axis and p − position is below the outer cone angle, with the smooth angular falloff
``cone_factor`` between the inner and outer angles. Its shadow volume is its point light's volume for the
casters that can reach the cone (``boxes_meet_cone``).
"""

import math
from dataclasses import dataclass

import numpy as np

from .errors import BadInput

#: The numeric range svkit is exact in (docs/FORMAT.md, "Numeric range"). Coordinates of mesh vertices and
#: point lights beyond MAX_COORDINATE are refused: the facing test and the light-cone planes take products
#: of up to four coordinates, which must stay finite (1e50⁴ = 1e200 < 1.8e308).
MAX_COORDINATE = 1e50
#: A directional light's largest component must be at least this: its squares must not underflow.
MIN_DIRECTION = 1e-50
#: KHR_lights_punctual's default outer cone angle (radians), and the largest it allows.
DEFAULT_OUTER_CONE = math.pi / 4
MAX_OUTER_CONE = math.pi / 2
#: The cone tests below widen the cone by this angle (radians) so that rounding never culls a caster or
#: unlights a point the exact cone reaches: conservative, as culling must be.
CONE_MARGIN = 1e-9


def parse_numbers(value, count: int, name: str, meaning: str) -> np.ndarray:
    """``count`` finite numbers from ``"a,b,c"`` or a sequence, as float64; BadInput naming ``name`` and
    what the numbers mean otherwise. The one parser behind lights, camera vectors and planes."""
    words = {3: "three", 4: "four"}.get(count, str(count))
    try:
        parts = value.split(",") if isinstance(value, str) else value
        numbers = [float(part) for part in parts]
    except (TypeError, ValueError):
        raise BadInput(f"{name} {value!r}: expected {words} numbers {meaning}") from None
    if len(numbers) != count:
        raise BadInput(f"{name} {value!r}: expected {words} numbers {meaning}")
    # (checked as Python floats: numpy's calls on a 4-vector cost more than the numbers — a light built from
    # a tuple took 68 µs, a whole light's bake on the 200-object level ~1.6 ms)
    if not all(math.isfinite(x) and abs(x) <= MAX_COORDINATE for x in numbers):
        raise BadInput(f"{name} {value!r}: numbers must be finite and at most {MAX_COORDINATE:g} in size")
    return np.array(numbers)


def _shown(light: np.ndarray) -> str:
    return ",".join(f"{x:g}" for x in light)


def _checked_vector(light: np.ndarray) -> np.ndarray:
    x, y, z, w = light.tolist()
    if w not in (0.0, 1.0):
        raise BadInput(f"light {_shown(light)}: W must be 1 (point light) or 0 (directional light)")
    if w == 0.0 and not (x or y or z):
        raise BadInput("directional light (0,0,0,0): the direction must not be zero")
    if w == 0.0 and max(abs(x), abs(y), abs(z)) < MIN_DIRECTION:
        raise BadInput(f"directional light {_shown(light)}: the direction's largest component must be at least "
                       f"{MIN_DIRECTION:g} (its squares would underflow)")
    return light


def _unit(vector: np.ndarray, name: str) -> np.ndarray:
    length = float(np.linalg.norm(vector))
    if not length > 0 or np.abs(vector).max() < MIN_DIRECTION:
        raise BadInput(f"{name}: the direction must not be zero")
    return vector / length


@dataclass(frozen=True, eq=False)
class Light:
    """One light. ``homogeneous``: the (4,) float64 vector above. ``spot_axis``: for a spot, the unit
    direction it shines along; ``inner_cone`` / ``outer_cone``: its cone half-angles in radians (0 <= inner
    < outer <= π/2, as in KHR_lights_punctual). ``color``, ``intensity``, ``range`` and ``name`` are carried
    for shading and for the file; the volume does not depend on them. Build with ``point``,
    ``directional``, ``spot`` or ``parse``."""

    homogeneous: np.ndarray
    spot_axis: np.ndarray | None = None
    inner_cone: float = 0.0
    outer_cone: float = 0.0
    color: tuple = (1.0, 1.0, 1.0)
    intensity: float = 1.0
    range: float | None = None
    name: str = ""

    def __post_init__(self):
        vector = _checked_vector(parse_numbers(self.homogeneous, 4, "light", "X,Y,Z,W"))
        object.__setattr__(self, "homogeneous", vector)
        color = tuple(parse_numbers(self.color, 3, "light colour", "R,G,B").tolist())
        if min(color) < 0:
            raise BadInput(f"light colour {color}: components must be >= 0")
        object.__setattr__(self, "color", color)
        if not (math.isfinite(self.intensity) and self.intensity >= 0):
            raise BadInput(f"light intensity {self.intensity}: must be a finite number >= 0")
        if self.range is not None and not (math.isfinite(self.range) and self.range > 0):
            raise BadInput(f"light range {self.range}: must be a finite number > 0")
        if self.spot_axis is None:
            return
        if vector[3] != 1.0:
            raise BadInput("spot light: needs a position (W = 1)")
        axis = _unit(parse_numbers(self.spot_axis, 3, "spot direction", "DX,DY,DZ"), "spot direction")
        object.__setattr__(self, "spot_axis", axis)
        inner, outer = float(self.inner_cone), float(self.outer_cone)
        if not (0.0 < outer <= MAX_OUTER_CONE):
            raise BadInput(f"spot light: outer cone angle {math.degrees(outer):g}° must be in (0°, 90°]")
        if not (0.0 <= inner < outer):
            raise BadInput(f"spot light: inner cone angle {math.degrees(inner):g}° must be >= 0° and below the "
                           f"outer angle {math.degrees(outer):g}°")
        object.__setattr__(self, "inner_cone", inner)
        object.__setattr__(self, "outer_cone", outer)

    def __eq__(self, other) -> bool:
        """Equal when everything the file records is equal (the vector and cone bit for bit)."""
        return isinstance(other, Light) and self.as_record() == other.as_record()

    def __hash__(self) -> int:
        return hash(repr(self.as_record()))

    @classmethod
    def point(cls, position, **details) -> "Light":
        return cls(np.append(parse_numbers(position, 3, "light position", "X,Y,Z"), 1.0), **details)

    @classmethod
    def directional_toward(cls, toward, **details) -> "Light":
        """A directional light; ``toward``: the direction *toward* the light (the reverse of its rays)."""
        return cls(np.append(parse_numbers(toward, 3, "light direction", "DX,DY,DZ"), 0.0), **details)

    @classmethod
    def spot(cls, position, direction, outer_cone: float = DEFAULT_OUTER_CONE, inner_cone: float = 0.0,
             **details) -> "Light":
        """A spot at ``position`` shining along ``direction``; cone half-angles in radians."""
        return cls(np.append(parse_numbers(position, 3, "light position", "X,Y,Z"), 1.0), spot_axis=direction,
                   inner_cone=inner_cone, outer_cone=outer_cone, **details)

    @classmethod
    def parse(cls, value) -> "Light":
        """A ``Light`` as is; a point or directional light from ``"x,y,z,w"`` or a 4-sequence."""
        return value if isinstance(value, Light) else cls(value)

    @classmethod
    def parse_spot(cls, value: str) -> "Light":
        """A spot from ``"X,Y,Z,DX,DY,DZ,OUTER[,INNER]"`` (position, direction, cone half-angles in degrees)."""
        try:
            numbers = [float(part) for part in value.split(",")]
        except ValueError:
            numbers = []
        if len(numbers) not in (7, 8):
            raise BadInput(f"spot {value!r}: expected X,Y,Z,DX,DY,DZ,OUTER[,INNER] (cone angles in degrees)")
        inner = math.radians(numbers[7]) if len(numbers) == 8 else 0.0
        return cls.spot(numbers[:3], numbers[3:6], math.radians(numbers[6]), inner)

    @property
    def kind(self) -> str:
        if self.homogeneous[3] == 0.0:
            return "directional"
        return "point" if self.spot_axis is None else "spot"

    @property
    def directional(self) -> bool:
        return bool(self.homogeneous[3] == 0.0)

    @property
    def is_spot(self) -> bool:
        return self.spot_axis is not None

    @property
    def position(self) -> np.ndarray | None:
        return None if self.directional else self.homogeneous[:3]

    @property
    def shown(self) -> str:
        """How tables and messages name the light."""
        vector = ",".join(f"{x:g}" for x in self.homogeneous)
        if not self.is_spot:
            return vector
        axis = ",".join(f"{x:.4g}" for x in self.spot_axis)
        return (f"spot {vector} → {axis}, cone {math.degrees(self.inner_cone):g}°–"
                f"{math.degrees(self.outer_cone):g}°")

    def toward(self, points: np.ndarray) -> np.ndarray:
        """(P, 3) unnormalised vectors from ``points`` toward the light."""
        return self.homogeneous[:3] - points * self.homogeneous[3]

    def cone_cosines(self, points: np.ndarray) -> np.ndarray:
        """(P,) cosine of the angle between the spot's axis and p − position (1 at the position itself)."""
        offset = np.asarray(points, np.float64) - self.homogeneous[:3]
        length = np.linalg.norm(offset, axis=1)
        return np.where(length > 0, offset @ self.spot_axis / np.where(length > 0, length, 1.0), 1.0)

    def in_cone(self, points: np.ndarray) -> np.ndarray:
        """(P,) bool: the light reaches these points' directions (always True for a point or directional
        light; for a spot, strictly inside its outer cone)."""
        if not self.is_spot:
            return np.ones(len(points), bool)
        return self.cone_cosines(points) > math.cos(self.outer_cone)

    def cone_factor(self, points: np.ndarray) -> np.ndarray:
        """(P,) KHR_lights_punctual angular attenuation: 1 inside the inner cone, 0 outside the outer one,
        ``t²`` between (t linear in the cosine). The shaders compute the same from ``cone_uniforms``."""
        if not self.is_spot:
            return np.ones(len(points))
        scale, offset = self.cone_uniforms()[3:]
        return np.clip(self.cone_cosines(points) * scale + offset, 0.0, 1.0) ** 2

    def cone_uniforms(self) -> tuple:
        """(axis x, y, z, scale, offset) for the shaders' ``u_spot``: attenuation = clamp(cos·scale + offset)²;
        a non-spot gets scale 0, offset 1 (attenuation 1 everywhere), so every shader has one code path."""
        if not self.is_spot:
            return (0.0, 0.0, 1.0, 0.0, 1.0)
        scale = 1.0 / max(1e-3, math.cos(self.inner_cone) - math.cos(self.outer_cone))
        return (*map(float, self.spot_axis), scale, -math.cos(self.outer_cone) * scale)

    def boxes_meet_cone(self, boxes: np.ndarray) -> np.ndarray:
        """(B,) bool for (B, 2, 3) boxes: False only where the box provably misses the spot's cone (True for
        every box of a non-spot light). Conservative: the box's bounding sphere must miss the cone (widened
        by ``CONE_MARGIN``), or the whole box lie behind the plane through the apex square to the axis."""
        boxes = np.asarray(boxes, np.float64).reshape(-1, 2, 3)
        if not self.is_spot:
            return np.ones(len(boxes), bool)
        centre = boxes.mean(axis=1)
        radius = np.linalg.norm(boxes[:, 1] - boxes[:, 0], axis=1) / 2
        offset = centre - self.homogeneous[:3]
        distance = np.linalg.norm(offset, axis=1)
        inside = distance <= radius * (1 + 1e-12)
        cosine = np.clip(offset @ self.spot_axis / np.where(inside, 1.0, distance), -1.0, 1.0)
        spread = np.arcsin(np.clip(radius / np.where(inside, 1.0, distance), 0.0, 1.0))
        sphere_meets = inside | (np.arccos(cosine) - spread <= self.outer_cone + CONE_MARGIN)
        corners = np.stack([np.where(np.array([i, j, k], bool), boxes[:, 1], boxes[:, 0])
                            for i in (0, 1) for j in (0, 1) for k in (0, 1)], axis=1)
        ahead = ((corners - self.homogeneous[:3]) @ self.spot_axis).max(axis=1)
        scale = np.abs(corners).max(axis=(1, 2)) + np.abs(self.homogeneous[:3]).max()
        return sphere_meets & (ahead >= -1e-12 * scale)

    def as_record(self) -> dict:
        """The light's entry in a bake file's header (docs/FORMAT.md)."""
        record = {"light": self.homogeneous.tolist(), "kind": self.kind, "color": list(self.color),
                  "intensity": self.intensity, "range": self.range, "name": self.name}
        if self.is_spot:
            record["spot"] = {"direction": self.spot_axis.tolist(), "inner_cone": self.inner_cone,
                              "outer_cone": self.outer_cone}
        return record

    @classmethod
    def from_record(cls, record: dict) -> "Light":
        """The inverse of ``as_record``; a format-1 entry (only ``light``) is a point or directional light."""
        spot = record.get("spot")
        details = {key: record[key] for key in ("color", "intensity", "range", "name") if record.get(key) is not None}
        if spot is None:
            light = cls(record["light"], **details)
        else:
            light = cls(record["light"], spot_axis=spot["direction"], inner_cone=float(spot["inner_cone"]),
                        outer_cone=float(spot["outer_cone"]), **details)
        if record.get("kind", light.kind) != light.kind:
            raise BadInput(f"light kind {record['kind']!r} does not match its vector and cone")
        return light


def as_vector(light) -> np.ndarray:
    """The (4,) homogeneous vector of a ``Light`` or of a 4-vector: what the numeric leaf functions use."""
    return light.homogeneous if isinstance(light, Light) else np.asarray(light, np.float64)


def extrude(points: np.ndarray, light) -> np.ndarray:
    """Directions (w = 0 points) to which ``points`` are pushed away from the light.

    This is the Doom 3 BFG vertex-shader rule ``v.xyz * L.w - L.xyz``: ``v - L`` for a point light, ``-d``
    (one point at infinity for all vertices) for a directional light.
    """
    light = as_vector(light)
    return points * light[3] - light[:3]
