"""svgeom: exact shadow-volume geometry for any triangle mesh (no GL).

``bake(meshes, lights) -> Bake``, ``Bake.save(path)``, ``load_bake(path) -> Bake``; ``Bake.volumes[i]``
holds one light's volume, ``Volume.expand()`` its explicit homogeneous triangles. For many lights, or a
moving one: ``prepare(meshes, BakeOptions(...)) -> PreparedScene`` once, then ``bake_light(prepared,
light) -> Volume`` per light (``bake_of(prepared, volumes)`` makes the ``Bake`` to save). A light is a
``Light`` (``Light.point``, ``Light.directional_toward``, ``Light.spot``) or a 4-vector ``(x, y, z, w)``.
``svgeom.reference`` is the CPU ground truth (segment crossings) and software counter (winding numbers) the
tests and ``svkit verify`` use.
"""

from .bake import bake, bake_light, bake_of
from .bakefile import Bake, load_bake
from .errors import BadFile, BadInput, CertificateError, SvkitError
from .lights import Light
from .options import BakeOptions
from .prepared import PreparedScene, prepare
from .volumes import DARK_CAP, LIGHT_CAP, SIDE, Group, Volume

__all__ = [
    "bake", "bake_light", "bake_of", "prepare", "PreparedScene", "BakeOptions", "Bake", "load_bake", "Volume",
    "Light", "Group", "SIDE", "LIGHT_CAP", "DARK_CAP",
    "SvkitError", "BadInput", "BadFile", "CertificateError",
]
__version__ = "0.1.0"
