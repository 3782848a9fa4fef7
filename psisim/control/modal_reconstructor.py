"""The modal reconstructor: the DM's commands built from the modes of its own surfaces over the
pupil, the poorly sensed and the finest of them filtered out.

The modes are the DM's eigenmodes over the aperture: with F the influence functions (pixels x
actuators) and W the aperture's weights (a pupil mean), the geometric covariance G = F^T W F
(actuators x actuators) has eigenvectors v_i and eigenvalues l_i (the mean square surface of the
pattern v_i); the modes b_i = v_i / sqrt(l_i) are orthonormal over the pupil (b_i^T G b_j =
delta_ij: unit RMS surface each). For Gaussian influence functions on a square grid a mode's
eigenvalue falls with its spatial frequency (|F^(k)|^2 of the influence function), so ordered by
it the basis runs from the lowest orders to waffle, and the patterns of actuators barely inside
the aperture (whose surface the pupil hardly sees) come last with it. These are the DM's
"mirror modes", the first diagonalisation of the double diagonalisation that makes KL modes
(Verinaud et al. 2024, A&A 681, A102, section 2). The second, by the turbulence's covariance,
mixes them within the same span; it is not made here: a cutoff in this order is one in spatial
frequency, as the DM's own fitting is.

The reconstructor over the modes kept, B (actuators x modes), is B D^+ with D = M B the
interaction matrix of the modes (slopes per metre RMS of surface) and D^+ its Tikhonov inverse.
Two filters choose the modes: ``cutoff``, the fraction of the modes kept in eigenvalue order
(the finest spatial frequencies and waffle removed), and ``sensitivity_threshold``, the
smallest response ||D e_i|| kept relative to the median over the modes kept by the cutoff (the
modes the sensor barely sees: the mode's noise and drift are amplified by 1 / sensitivity).
With every mode kept and no regularisation it is the zonal least-squares inverse M^+ (a test).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse

#: Eigenvalues below this share of the largest are null patterns of the DM over the aperture
#: (actuators the pupil does not see): never modes, whatever the cutoff.
NULL_EIGENVALUE = 1e-9


def dm_eigenmodes(influence, weights) -> tuple[np.ndarray, np.ndarray]:
    """The DM's eigenmodes over the aperture, orthonormal over ``weights``, by falling
    eigenvalue (see the module docstring).

    Parameters
    ----------
    influence : matrix (pixels x actuators), sparse or dense
        Surface [m] of each actuator's unit command.
    weights : ndarray, (pixels,)
        The aperture's weights, summing to 1.

    Returns
    -------
    modes : ndarray, (actuators, modes)
        Each mode's actuator commands for 1 m RMS of surface over the aperture.
    eigenvalues : ndarray, (modes,)
        The mean square surface of each mode's unit-norm actuator pattern, falling.
    """
    weighted = scipy.sparse.diags(np.asarray(weights, float)) @ influence
    geometric = influence.T @ weighted
    geometric = np.asarray(geometric.toarray() if hasattr(geometric, "toarray") else geometric)
    eigenvalues, vectors = np.linalg.eigh((geometric + geometric.T) / 2)
    order = np.argsort(eigenvalues)[::-1]
    eigenvalues, vectors = eigenvalues[order], vectors[:, order]
    real = eigenvalues > NULL_EIGENVALUE * eigenvalues[0]
    return vectors[:, real] / np.sqrt(eigenvalues[real]), eigenvalues[real]


def kept_modes(
    interaction: np.ndarray, modes: np.ndarray, cutoff: float, sensitivity_threshold: float
) -> tuple[np.ndarray, np.ndarray]:
    """The modes kept and their interaction matrix.

    Parameters
    ----------
    interaction : ndarray, (slopes, actuators)
        The zonal interaction matrix [slopes per m of surface].
    modes : ndarray, (actuators, modes)
        `dm_eigenmodes`, by falling eigenvalue.
    cutoff : float
        The fraction of ``modes`` kept, from the first (0 < cutoff <= 1).
    sensitivity_threshold : float
        Modes whose response is below this share of the median response of those within the
        cutoff are dropped too (0: none).

    Returns
    -------
    modes : ndarray, (actuators, kept)
    modal_interaction : ndarray, (slopes, kept), float32
    """
    if not 0 < cutoff <= 1:
        raise ValueError(f"the modal cutoff must be in (0, 1], not {cutoff}")
    modes = modes[:, : max(1, round(cutoff * modes.shape[1]))]
    modal = np.asarray(interaction @ modes.astype(interaction.dtype), dtype=np.float32)
    sensitivity = np.linalg.norm(modal, axis=0)
    seen = sensitivity >= sensitivity_threshold * np.median(sensitivity)
    return modes[:, seen], modal[:, seen]


def modal_inverse(
    interaction: np.ndarray,
    modes: np.ndarray,
    rcond: float,
    cutoff: float,
    sensitivity_threshold: float,
    invert,
) -> np.ndarray:
    """The modal reconstructor B D^+ (actuators x slopes, float32) of the modes kept
    (`kept_modes`), D^+ = ``invert(D, rcond)`` (a Tikhonov inverse)."""
    kept, modal = kept_modes(interaction, modes, cutoff, sensitivity_threshold)
    return np.asarray(kept.astype(np.float32) @ invert(modal, rcond), dtype=np.float32)


def mode_coefficients(modes: np.ndarray, eigenvalues: np.ndarray) -> np.ndarray:
    """The matrix that takes an actuator vector to its coefficients on `dm_eigenmodes`
    (modes x actuators), P = B^T G = diag(l) B^T: P B = 1."""
    return (modes * eigenvalues).T


def scale_dm_modes(
    matrix: np.ndarray, modes: np.ndarray, eigenvalues: np.ndarray, factors, columns: int = 2048
) -> None:
    """Scale, in place, each of `dm_eigenmodes`' part of every command of the reconstructor
    ``matrix`` (actuators x slopes) by its factor: R -> R + B diag(F - 1) P R (P:
    `mode_coefficients`; the part of R outside the modes' span, if any, is left as it is),
    ``columns`` slopes at a time."""
    coefficients = mode_coefficients(modes, eigenvalues).astype(matrix.dtype)
    changed = (modes * (np.asarray(factors, float) - 1)).astype(matrix.dtype)
    for start in range(0, matrix.shape[1], columns):
        block = slice(start, start + columns)
        matrix[:, block] += changed @ (coefficients @ matrix[:, block])
