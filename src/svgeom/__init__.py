"""svgeom: exact shadow-volume geometry for any triangle mesh (no GL).

``bake(meshes, lights) -> Bake``, ``Bake.save(path)``, ``load_bake(path) -> Bake``; ``Bake.volumes[i]``
holds one light's volume, ``Volume.expand()`` its explicit homogeneous triangles. ``svgeom.reference`` is the
CPU ground truth (segment crossings) and software counter (winding numbers) the tests and ``svkit verify``
use.
"""

from .bake import bake
from .bakefile import Bake, load_bake
from .errors import BadFile, BadInput, CertificateError, SvkitError
from .volumes import DARK_CAP, LIGHT_CAP, SIDE, Group, Volume

__all__ = [
    "bake", "Bake", "load_bake", "Volume", "Group", "SIDE", "LIGHT_CAP", "DARK_CAP",
    "SvkitError", "BadInput", "BadFile", "CertificateError",
]
__version__ = "0.1.0"
