"""What a bake is asked to do: one dataclass, recorded in the file as given."""

from dataclasses import asdict, dataclass

import numpy as np

from .errors import BadInput
from .intake import DEFAULT_WELD_TOL


@dataclass(frozen=True)
class BakeOptions:
    """``weld_tol``: weld tolerance relative to the scene diagonal (used when the scene is loaded from
    meshes; a prepared ``SceneMesh`` keeps its own, which the file then records). ``caps=False``: a z-pass-
    only bake (no caps emitted). ``general``: the general per-triangle scheme for closed components too.
    ``cull``: drop casters wholly in shadow or unable to reach any receiver box. ``clamp``: cut each volume
    beyond (and, where it floats above them, before) the receiver boxes it reaches. Neither changes the
    shadow state of any point inside a receiver's box."""

    weld_tol: float = DEFAULT_WELD_TOL
    caps: bool = True
    general: bool = False
    cull: bool = True
    clamp: bool = True

    def __post_init__(self):
        if not isinstance(self.weld_tol, (int, float)) or self.weld_tol < 0 or not np.isfinite(self.weld_tol):
            raise BadInput(f"weld tolerance {self.weld_tol}: must be a finite number >= 0")

    def as_dict(self) -> dict:
        return asdict(self)
