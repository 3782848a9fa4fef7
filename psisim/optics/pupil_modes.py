"""The pupil's low-order modes: piston, tip and tilt orthonormal over the aperture's weights, and
what the loop measures with them (the residual's RMS with piston removed, its tip and tilt as
angles on the sky).
"""

from __future__ import annotations

import math

import numpy as np

from psisim.optics import pupils

#: Milliarcseconds per radian.
RAD_TO_MAS = 180 / math.pi * 3600e3


def remove_modes(phase: np.ndarray, basis: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Subtract the weighted projection of ``phase`` on orthonormal ``basis`` vectors."""
    coefficients = basis @ (weights * phase)
    return phase - coefficients @ basis


def _gradient(mode: np.ndarray, coordinate: np.ndarray, weights: np.ndarray) -> float:
    """The weighted least-squares slope of ``mode`` along ``coordinate`` [per m]."""
    centred = coordinate - np.sum(weights * coordinate) / np.sum(weights)
    return float(np.sum(weights * mode * centred) / np.sum(weights * centred**2))


class PupilModes:
    """Piston, tip and tilt over an aperture.

    Parameters
    ----------
    grid : hcipy.Grid
        The pupil grid.
    aperture : array_like
        The aperture's transmission on ``grid``.

    Attributes
    ----------
    weights : ndarray
        The aperture's transmission normalised to a sum of 1 (the weights of every pupil mean).
    basis : ndarray, shape (3, pixels)
        Piston, tip and tilt, orthonormal over ``weights``.
    mas_per_coefficient : ndarray, shape (2,)
        The wavefront's tilt on the sky [mas] per coefficient [m] of the tip and of the tilt
        mode: each mode's slope across the pupil (its least-squares gradient along x or y).
    """

    def __init__(self, grid, aperture):
        weights = np.asarray(aperture, dtype=float)
        self.weights = weights / weights.sum()
        self.basis = pupils.tip_tilt_basis(grid, self.weights)
        self.mas_per_coefficient = np.array(
            [
                _gradient(mode, coordinate, self.weights) * RAD_TO_MAS
                for mode, coordinate in zip(self.basis[1:], (grid.x, grid.y), strict=True)
            ]
        )

    @property
    def tip_tilt(self) -> np.ndarray:
        """The tip and tilt modes, shape (2, pixels)."""
        return self.basis[1:]

    def tip_tilt_mas(self, wavefront: np.ndarray) -> np.ndarray:
        """The tip and tilt of a wavefront [m] as angles on the sky [mas]."""
        return (self.basis[1:] @ (self.weights * wavefront)) * self.mas_per_coefficient

    def wavefront_of_angles(self, angles_mas: np.ndarray) -> np.ndarray:
        """The wavefront [m] that tilts the image by ``angles_mas`` (tip, tilt) on the sky."""
        return (angles_mas / self.mas_per_coefficient) @ self.basis[1:]

    def mean_square(self, wavefront: np.ndarray, removed: int = 1) -> float:
        """The mean square [m^2] of a wavefront over the aperture with its first ``removed``
        modes taken out (1: piston; 3: piston, tip and tilt)."""
        residual = remove_modes(wavefront, self.basis[:removed], self.weights)
        return float(np.sum(self.weights * residual**2))

    def rms(self, wavefront: np.ndarray) -> float:
        """The piston-removed RMS [m] of a wavefront over the aperture."""
        return math.sqrt(self.mean_square(wavefront))


def orthonormalised(shapes, weights: np.ndarray, against=()) -> np.ndarray:
    """The rows of ``shapes`` made orthonormal over ``weights`` and to the orthonormal rows
    ``against`` (Gram-Schmidt, twice for accuracy); a shape the earlier ones already span is
    dropped. Shape (kept, pixels)."""
    basis, kept = list(against), []
    for shape in shapes:
        for _ in range(2):
            for previous in basis:
                shape = shape - np.sum(weights * shape * previous) * previous
        norm = math.sqrt(np.sum(weights * shape * shape))
        if norm > 1e-6:
            basis.append(shape / norm)
            kept.append(shape / norm)
    return np.array(kept)


def petal_modes(fragments, modes: PupilModes) -> np.ndarray:
    """The petal modes: the pistons of the pupil's fragments (``fragments``, pixels x
    fragments, `psisim.optics.pupils.pupil_fragments`) made orthonormal over the aperture's
    weights and orthogonal to piston, tip and tilt (`orthonormalised`; a fragment's piston that
    the others' already span is dropped: six fragments give five modes), shape (modes,
    pixels)."""
    columns = np.asarray(fragments.toarray() if hasattr(fragments, "toarray") else fragments).T
    shapes = [(column > 0).astype(float) for column in columns]
    return orthonormalised(shapes, modes.weights, modes.basis)
