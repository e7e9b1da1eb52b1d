"""Homogeneous lights.

A light is a 4-vector: a point light is ``(x, y, z, 1)``, a directional light ``(dx, dy, dz, 0)`` pointing
*toward* the light. Keeping one representation lets every formula below (facing, extrusion, ground truth)
treat both kinds with the same algebra: a point at infinity is just ``w = 0``.
"""

import numpy as np

from .errors import BadInput

#: The numeric range svkit is exact in (docs/FORMAT.md, "Numeric range"). Coordinates of mesh vertices and
#: point lights beyond MAX_COORDINATE are refused: the facing test and the light-cone planes take products
#: of up to four coordinates, which must stay finite (1e50⁴ = 1e200 < 1.8e308).
MAX_COORDINATE = 1e50
#: A directional light's largest component must be at least this: its squares must not underflow.
MIN_DIRECTION = 1e-50


def parse_numbers(value, count: int, name: str, meaning: str) -> np.ndarray:
    """``count`` finite numbers from ``"a,b,c"`` or a sequence, as float64; BadInput naming ``name`` and
    what the numbers mean otherwise. The one parser behind lights, camera vectors and planes."""
    words = {3: "three", 4: "four"}.get(count, str(count))
    try:
        parts = value.split(",") if isinstance(value, str) else value
        numbers = np.asarray([float(part) for part in parts], np.float64)
    except (TypeError, ValueError):
        raise BadInput(f"{name} {value!r}: expected {words} numbers {meaning}") from None
    if numbers.shape != (count,):
        raise BadInput(f"{name} {value!r}: expected {words} numbers {meaning}")
    if not np.all(np.isfinite(numbers)) or np.abs(numbers).max() > MAX_COORDINATE:
        raise BadInput(f"{name} {value!r}: numbers must be finite and at most {MAX_COORDINATE:g} in size")
    return numbers


def parse_light(value) -> np.ndarray:
    """Return a validated float64 (4,) light from a sequence or a ``"x,y,z,w"`` string."""
    light = parse_numbers(value, 4, "light", "X,Y,Z,W")
    shown = ",".join(f"{x:g}" for x in light)
    if light[3] not in (0.0, 1.0):
        raise BadInput(f"light {shown}: W must be 1 (point light) or 0 (directional light)")
    if light[3] == 0.0 and not np.any(light[:3]):
        raise BadInput("directional light (0,0,0,0): the direction must not be zero")
    if light[3] == 0.0 and np.abs(light[:3]).max() < MIN_DIRECTION:
        raise BadInput(f"directional light {shown}: the direction's largest component must be at least "
                       f"{MIN_DIRECTION:g} (its squares would underflow)")
    return light


def is_directional(light: np.ndarray) -> bool:
    return bool(light[3] == 0.0)


def extrude(points: np.ndarray, light: np.ndarray) -> np.ndarray:
    """Directions (w = 0 points) to which ``points`` are pushed away from the light.

    This is the Doom 3 BFG vertex-shader rule ``v.xyz * L.w - L.xyz``: ``v - L`` for a point light, ``-d``
    (one point at infinity for all vertices) for a directional light.
    """
    return points * light[3] - light[:3]
