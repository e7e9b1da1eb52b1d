"""What a bake is asked to do: one dataclass, recorded in the file as given."""

from dataclasses import asdict, dataclass

import numpy as np

from .errors import BadInput
from .intake import DEFAULT_WELD_TOL, MAX_TRIANGLES


@dataclass(frozen=True)
class BakeOptions:
    """``weld_tol``: weld tolerance relative to the scene diagonal (used when the scene is loaded from
    meshes; a prepared ``SceneMesh`` keeps its own, which the file then records). ``caps=False``: a z-pass-
    only bake (no caps emitted). ``general``: the general per-triangle scheme for closed components too.
    ``cull``: drop casters wholly in shadow or unable to reach any receiver box. ``clamp``: cut each volume
    beyond (and, where it floats above them, before) the receiver boxes it reaches. Neither changes the
    shadow state of any point inside a receiver's box. ``max_triangles``: inputs that hold (or whose glTF
    nodes expand to) more triangles are refused before they are expanded."""

    weld_tol: float = DEFAULT_WELD_TOL
    caps: bool = True
    general: bool = False
    cull: bool = True
    clamp: bool = True
    max_triangles: int = MAX_TRIANGLES

    def __post_init__(self):
        if not isinstance(self.weld_tol, (int, float)) or self.weld_tol < 0 or not np.isfinite(self.weld_tol):
            raise BadInput(f"weld tolerance {self.weld_tol}: must be a finite number >= 0")
        if not isinstance(self.max_triangles, int) or self.max_triangles < 1:
            raise BadInput(f"--max-triangles {self.max_triangles}: must be a positive whole number")

    def as_dict(self) -> dict:
        return asdict(self)
