"""Reductions across the three columns of (N, 3) arrays, taken column by column.

numpy 2.4 walks a reduction over rows this short (``any``, ``all``, ``min``, ``max`` or ``sum`` with
``axis=1``) three values at a time, several times as long as the same operation on the three columns: a
mask of a million triangle corners, a light's 200 object boxes. These give the same values: ``sum3`` adds
in the row's order, as numpy's reduction of three values does, and the others are exact.
(``intake.bounds`` does the same along the other axis.)
"""

import numpy as np


def any3(mask: np.ndarray) -> np.ndarray:
    """``np.any(mask, axis=1)`` of an (N, 3) mask."""
    return mask[:, 0] | mask[:, 1] | mask[:, 2]


def all3(mask: np.ndarray) -> np.ndarray:
    """``np.all(mask, axis=1)``."""
    return mask[:, 0] & mask[:, 1] & mask[:, 2]


def min3(x: np.ndarray) -> np.ndarray:
    """``x.min(axis=1)``."""
    return np.minimum(np.minimum(x[:, 0], x[:, 1]), x[:, 2])


def max3(x: np.ndarray) -> np.ndarray:
    """``x.max(axis=1)``."""
    return np.maximum(np.maximum(x[:, 0], x[:, 1]), x[:, 2])


def sum3(x: np.ndarray) -> np.ndarray:
    """``x.sum(axis=1)``, (x0 + x1) + x2."""
    return x[:, 0] + x[:, 1] + x[:, 2]
