"""Gains of named pupil modes within the DM's zonal reconstructor, set in the matrix itself.

With M the coefficients of the named modes in each actuator's surface (modes x actuators, over
the aperture's weights) and A = M^T (M M^T)^-1 the actuator patterns that make them (M A = 1),
the reconstructor R becomes (1 + A (F - 1) M) R for the modes' factors F (diagonal): then
M R' = F M R, each mode's part of every command scaled by its factor and the rest left as it
was. A factor 0 leaves the mode to another loop (tip and tilt to the tip/tilt mirror,
`leave_tip_tilt`); a factor f gives the mode the gain f g in the integrator of gain g (the
petal modes' own gain, ``loop.petal_gain``). The product of the loop is unchanged in cost: the
factors are in the matrix.
"""

from __future__ import annotations

import numpy as np

from psisim.optics.pupil_modes import PupilModes


def scale_modes(
    matrix: np.ndarray, influence, weights, shapes: np.ndarray, factors, rows: int = 512
) -> None:
    """Scale, in place, what the reconstructor ``matrix`` (actuators x slopes) puts into each
    of the modes ``shapes`` (modes x pixels, over ``weights``) by its factor (see the module
    docstring)."""
    overlap = (influence.T @ (np.asarray(weights)[:, None] * np.asarray(shapes).T)).T
    patterns = overlap.T @ np.linalg.inv(overlap @ overlap.T)
    change = (np.asarray(factors, float) - 1)[:, None] * (overlap @ matrix)  # (modes, slopes)
    for start in range(0, matrix.shape[0], rows):
        block = slice(start, start + rows)
        matrix[block] += (patterns[block] @ change).astype(matrix.dtype)


def leave_tip_tilt(matrix: np.ndarray, influence, modes: PupilModes, rows: int = 512) -> None:
    """Make the DM's reconstructor leave tip and tilt to the tip/tilt mirror, in place: from
    every command it gives, take out the actuator pattern of tip and tilt, so that the DM's
    surface has none (`scale_modes` with factors 0). Otherwise the two loops would both correct
    tip/tilt, the DM through the uneven slope response at the pupil's edge."""
    scale_modes(matrix, influence, modes.weights, modes.tip_tilt, (0.0, 0.0), rows)
