"""Which receiver boxes each caster's volume may meet, as one list per caster.

Culling by reach finds, for every caster, the object boxes its volume may meet; the renderer uses that to
skip the volumes of casters whose receivers are all out of view. Casters mostly meet a handful of boxes,
so the lists are kept compressed (CSR: ``offsets`` (O + 1,) into ``boxes``), not as an (O, O) matrix: on
the 2,000-object level that matrix was 4 MB a light in memory (0.5 MB in the file), the lists ~60 kB.
"""

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class Reach:
    """Caster i may meet the boxes ``boxes[offsets[i]:offsets[i + 1]]`` (ascending)."""

    offsets: np.ndarray  # (O + 1,) int64
    boxes: np.ndarray  # (P,) int32

    @classmethod
    def from_matrix(cls, matrix: np.ndarray) -> "Reach":
        """The lists of an (O, O) bool matrix, row i being caster i's boxes."""
        casters, boxes = np.nonzero(matrix)  # row by row, each row's columns ascending
        offsets = np.zeros(len(matrix) + 1, np.int64)
        np.cumsum(np.bincount(casters, minlength=len(matrix)), out=offsets[1:])
        return cls(offsets, boxes.astype(np.int32))

    @property
    def count(self) -> int:
        return len(self.offsets) - 1

    def matrix(self) -> np.ndarray:
        """(O, O) bool: caster i may meet box j."""
        dense = np.zeros((self.count, self.count), bool)
        dense[np.repeat(np.arange(self.count), np.diff(self.offsets)), self.boxes] = True
        return dense

    def casters_meeting(self, wanted: np.ndarray) -> np.ndarray:
        """(O,) bool: the casters that may meet one of the ``wanted`` (O,) boxes."""
        hits = np.zeros(len(self.boxes) + 1, np.int64)  # wanted boxes among the first k list entries
        np.cumsum(wanted[self.boxes], out=hits[1:])
        return hits[self.offsets[1:]] > hits[self.offsets[:-1]]

    def same_as(self, other: "Reach") -> bool:
        return np.array_equal(self.offsets, other.offsets) and np.array_equal(self.boxes, other.boxes)
