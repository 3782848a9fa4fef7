"""The deformable mirror: Gaussian influence functions, infinite stroke, illuminated actuators.

HCIPy's `make_gaussian_influence_functions` on ``actuators_across`` actuators with a pitch of
D / actuators_across and the definition's coupling to the nearest neighbour (``[dm] coupling``,
HCIPy's 15% by default; `psidesign.budget.dm_fitting` fits the same influence functions). Only
the actuators whose influence function puts at least 10% of its power inside the aperture are
kept (HCIPy's `find_illuminated_actuators` rule, recomputed here because that function fails
on the sparse influence functions HCIPy returns).
"""

from __future__ import annotations

import math

import hcipy
import numpy as np
import scipy.sparse

ILLUMINATED_POWER_FRACTION = 0.1


def make_deformable_mirror(config, grid, aperture) -> hcipy.DeformableMirror:
    """The DM: HCIPy's Gaussian influence functions on ``actuators_across`` x ``actuators_across``
    at a pitch of D / actuators_across [m], keeping only the actuators whose influence has at
    least `ILLUMINATED_POWER_FRACTION` of its power inside the aperture."""
    pitch = config.diameter / config.actuators_across
    basis = hcipy.make_gaussian_influence_functions(
        grid, config.actuators_across, pitch, crosstalk=config.dm_coupling
    )
    matrix = scipy.sparse.csc_matrix(basis.transformation_matrix)
    power = np.asarray(matrix.multiply(matrix).sum(axis=0)).ravel()
    inside = scipy.sparse.diags((np.asarray(aperture) > 0).astype(float))
    masked = np.asarray((inside @ matrix.multiply(matrix)).sum(axis=0)).ravel()
    illuminated = masked >= ILLUMINATED_POWER_FRACTION * power
    return hcipy.DeformableMirror(hcipy.ModeBasis(matrix[:, illuminated], grid))


class InfluenceMirror:
    """The DM as the loop drives it: its surface [m] as its sparse influence functions times
    the actuator strokes [m], in ``dtype`` (float32 for the fast engine).

    Parameters
    ----------
    mirror : hcipy.DeformableMirror
        From `make_deformable_mirror`.
    dtype : numpy dtype
        What the influence functions and the strokes are multiplied in.
    """

    def __init__(self, mirror: hcipy.DeformableMirror, dtype=np.float64):
        #: The influence functions, (pixels, actuators), float64.
        self.influence = mirror.influence_functions.transformation_matrix.tocsr()
        #: The influence functions in ``dtype``, what the surfaces are computed with.
        self.matrix = self.influence.astype(dtype, copy=False)  # float64: the same matrix
        self.dtype = dtype

    @property
    def actuator_count(self) -> int:
        return self.influence.shape[1]

    def surface(self, actuators: np.ndarray) -> np.ndarray:
        """The surface [m] for one vector of strokes [m]."""
        return self.matrix @ np.asarray(actuators, self.dtype)

    def surfaces(self, actuators: np.ndarray) -> np.ndarray:
        """The surfaces (B, pixels) [m] for strokes (B, actuators) [m]."""
        return (self.matrix @ np.asarray(actuators, self.dtype).T).T


class StockMirror(InfluenceMirror):
    """HCIPy's own `DeformableMirror` computing the surface (the reference engine's)."""

    def __init__(self, mirror: hcipy.DeformableMirror):
        super().__init__(mirror)
        self.mirror = mirror

    def surface(self, actuators):
        self.mirror.actuators = actuators
        return np.asarray(self.mirror.surface)

    def surfaces(self, actuators):
        return np.array([self.surface(a) for a in actuators])


def actuator_cells(influence, grid, actuators_across: int, diameter: float) -> np.ndarray:
    """Each actuator's cell on the actuators_across x actuators_across DM grid (row-major index),
    from the pixel where its influence function peaks (its centre, on the grid or near it)."""
    influence = scipy.sparse.csc_matrix(influence)
    peaks = np.asarray(abs(influence).argmax(axis=0)).ravel()
    pitch = diameter / actuators_across
    rows, columns = (
        np.clip(
            np.rint(np.asarray(c)[peaks] / pitch + (actuators_across - 1) / 2),
            0,
            actuators_across - 1,
        ).astype(int)
        for c in (grid.y, grid.x)
    )
    return rows * actuators_across + columns


def actuator_map(values: np.ndarray, cells: np.ndarray, actuators_across: int) -> np.ndarray:
    """Actuator ``values`` on the DM's square grid, NaN where no actuator is kept."""
    image = np.full(actuators_across**2, math.nan)
    image[cells] = values
    return image.reshape(actuators_across, actuators_across)


def illuminated_fraction(influence, aperture) -> np.ndarray:
    """Each actuator's share of its influence function's power that the aperture transmits."""
    influence = scipy.sparse.csc_matrix(influence)
    squared = influence.multiply(influence)
    power = np.asarray(squared.sum(axis=0)).ravel()
    inside = np.asarray(squared.T @ np.asarray(aperture, float)).ravel()
    return inside / power


def slaving_matrix(cells: np.ndarray, valid: np.ndarray, actuators_across: int):
    """The actuators' strokes from those of the ``valid`` ones, (actuators x valid), sparse: a
    valid actuator follows its own command, any other the mean of its valid neighbours among
    the eight around it (none: it stays flat), as Keck's, SPHERE's and GPI's slaved actuators
    do. ``cells`` are the actuators' cells on the DM's square grid (`actuator_cells`)."""
    valid = np.asarray(valid, bool)
    column_of = np.full(actuators_across**2, -1)
    column_of[cells[valid]] = np.arange(np.count_nonzero(valid))
    rows, columns, values = [], [], []
    for index, cell in enumerate(cells):
        if valid[index]:
            rows.append(index)
            columns.append(column_of[cell])
            values.append(1.0)
            continue
        row, column = divmod(int(cell), actuators_across)
        near = [
            column_of[(row + dr) * actuators_across + column + dc]
            for dr in (-1, 0, 1)
            for dc in (-1, 0, 1)
            if (dr or dc)
            and 0 <= row + dr < actuators_across
            and 0 <= column + dc < actuators_across
            and column_of[(row + dr) * actuators_across + column + dc] >= 0
        ]
        rows += [index] * len(near)
        columns += near
        values += [1.0 / max(len(near), 1)] * len(near)
    return scipy.sparse.csr_matrix(
        (values, (rows, columns)), shape=(len(cells), np.count_nonzero(valid))
    )
