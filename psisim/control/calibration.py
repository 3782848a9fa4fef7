"""Calibration: interaction matrix, Tikhonov reconstructor, and the store that keeps them.

The interaction matrix is measured as in the paper (section 3.1): each actuator is poked by +/- a
probe of ``probe_fraction`` x the WFS wavelength (surface), with noiseless frames of the full
modulated pyramid; a column is (s(+p) - s(-p)) / (2 p), slopes per metre of actuator. The fast
engine can instead take each column as the exact derivative that push-pull approximates, from one
linearised frame (``[simulation] interaction = "jacobian"``,
`psisim.engines.fast.JacobianCalibration`). The reconstructor is the Tikhonov-regularised
inverse, `hcipy.inverse_tikhonov(M, rcond)`, or the same matrix by the normal equations
(`tikhonov_inverse`).

The store keeps one folder per kind of product (SPECULA's calibration manager, simplified), each
product a ``.npz`` named by the hash of exactly what it depends on (`SimulationConfig.
calibration_key`), written atomically and reused by every run with the same key.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

import hcipy
import numpy as np

from psidesign.errors import DesignError
from psidesign.files import write_atomically

STORE_VARIABLE = "PSISIM_CALIBRATION_DIR"


def store_location(given: str | os.PathLike | None = None) -> tuple[Path, str]:
    """Where the calibration store is, and what said so (for messages): ``given`` (the
    ``--calibration-dir`` option), else ``$PSISIM_CALIBRATION_DIR``, else
    ``~/.cache/psisim/calibration``."""
    if given:
        return Path(given), "--calibration-dir"
    if os.environ.get(STORE_VARIABLE):
        return Path(os.environ[STORE_VARIABLE]), f"${STORE_VARIABLE}"
    return Path.home() / ".cache/psisim/calibration", "the calibration store"


def default_store_path() -> Path:
    """``$PSISIM_CALIBRATION_DIR``, else ``~/.cache/psisim/calibration``."""
    return store_location()[0]


def _damaged(path: Path, error: Exception) -> DesignError:
    return DesignError(
        f"{path}: a damaged calibration product ({type(error).__name__}: {error}); remove it "
        "and the next run measures it again"
    )


class CalibrationStore:
    """On-disk calibration products, one folder per kind, keyed by a configuration hash."""

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)

    def path(self, kind: str, key: str) -> Path:
        return self.root / kind / f"{key}.npz"

    def holds(self, key: str) -> bool:
        """Whether the store has the reconstructor of ``key`` (a run of it calibrates nothing);
        one cut short is refused in one line, read no further than its zip directory (which a
        truncated file lacks), so that a run is refused before it starts."""
        path = self.path("reconstructor", key)
        if not path.exists():
            return False
        try:
            zipfile.ZipFile(path).close()
        except (OSError, zipfile.BadZipFile) as error:
            raise _damaged(path, error) from None
        return True

    def load(self, kind: str, key: str) -> dict | None:
        """The arrays of a product, None when the store lacks it; a damaged one is refused in
        one line naming it, since only a crash of the disk or a hand can damage a file that is
        written atomically."""
        path = self.path(kind, key)
        if not path.exists():
            return None
        try:
            with np.load(path) as data:
                return {name: data[name] for name in data.files}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as error:
            raise _damaged(path, error) from None

    def save(self, kind: str, key: str, **arrays) -> Path:
        path = self.path(kind, key)
        path.parent.mkdir(parents=True, exist_ok=True)

        def write(temporary: Path) -> None:
            with temporary.open("wb") as handle:
                np.savez(handle, **arrays)

        return write_atomically(path, write)


def push_pull_columns(frames, raw_slopes, indices, actuators: int, probe: float) -> np.ndarray:
    """Interaction-matrix columns by push-pull (paper section 3.1): for actuator ``indices``,
    the slopes of frames with each actuator at +probe and -probe [m of surface],
    (s(+p) - s(-p)) / (2 p), shape (slopes, len(indices)).

    Parameters
    ----------
    frames : callable
        Noiseless WFS images for a batch of actuator vectors, shape (B, actuators) -> (B, pixels).
    raw_slopes : callable
        Slopes of one image.
    """
    count = len(indices)
    pokes = np.zeros((2 * count, actuators))
    pokes[np.arange(count), indices] = probe
    pokes[count + np.arange(count), indices] = -probe
    images = frames(pokes)
    return np.array(
        [
            (raw_slopes(images[row]) - raw_slopes(images[count + row])) / (2 * probe)
            for row in range(count)
        ]
    ).T


def measure_interaction_matrix(columns, actuators: int, batches, progress=None) -> np.ndarray:
    """Interaction matrix, shape (slopes, actuators) [1 / m of surface], float32.

    Parameters
    ----------
    columns : callable
        Columns for an array of actuator indices, shape (slopes, len(indices)): by push-pull
        (`push_pull_columns`) or by the WFS's Jacobian (the fast engine's).
    batches : iterable of ndarray
        The actuator indices measured together, covering every actuator once; each actuator is
        still measured on its own, so batching changes the speed, not the result.
    progress : callable, optional
        Called with the number of actuators done after each batch, and the number in all.
    """
    matrix = None
    for indices in batches:
        part = columns(indices)
        if matrix is None:  # float32: the IM of PSI-Red is 1.7 GB so, 3.3 GB in float64
            matrix = np.empty((part.shape[0], actuators), dtype=np.float32)
        matrix[:, indices] = part
        if progress is not None:
            progress(len(indices), actuators)
    return matrix


def largest_eigenvalue(symmetric: np.ndarray) -> float:
    """Largest eigenvalue of a dense symmetric matrix by Lanczos iterations (ARPACK's
    ``eigsh``): the same value as a dense ``eigh`` to round-off, in seconds instead of the
    minutes a dense decomposition of the 10,888-actuator PSI-Red normal matrix takes."""
    from scipy.sparse.linalg import eigsh

    return float(eigsh(symmetric, k=1, which="LA", return_eigenvectors=False)[0])


def tikhonov_inverse(matrix: np.ndarray, rcond: float, block: int = 4096) -> np.ndarray:
    """Tikhonov-regularised inverse, V diag(s / (s^2 + (rcond s_max)^2)) U^T.

    Computed through the normal equations, (M^T M + alpha^2 I)^-1 M^T with alpha = rcond s_max,
    which is the same matrix as `hcipy.inverse_tikhonov` (write M = U S V^T) without an SVD and its
    dense U. M^T M is accumulated in float64 over blocks of rows by symmetric rank-k updates
    (BLAS ``dsyrk``, half the work of a general product), so that no float64 copy of M is ever
    whole; s_max^2 is its largest eigenvalue (`largest_eigenvalue`); the Cholesky factor and the
    solves are float64, the result float32 (the loop's precision). Peak memory is about
    M (float32) + 2 M^T M (float64) + the result (float32).
    """
    import scipy.linalg
    from scipy.linalg.blas import dsyrk

    slopes, actuators = matrix.shape
    normal = np.zeros((actuators, actuators), order="F")
    for start in range(0, slopes, block):
        rows = np.asarray(matrix[start : start + block], dtype=np.float64)
        # rows.T is Fortran-ordered: BLAS reads it without a copy; C = A A^T + C, upper half.
        normal = dsyrk(1.0, rows.T, beta=1.0, c=normal, trans=0, lower=0, overwrite_c=1)
    normal += np.triu(normal, 1).T  # the lower half from the upper
    largest = largest_eigenvalue(normal)
    normal[np.diag_indices_from(normal)] += rcond**2 * largest
    factor = scipy.linalg.cho_factor(normal, overwrite_a=True, check_finite=False)
    result = np.empty((actuators, slopes), dtype=np.float32)
    for start in range(0, slopes, block):
        rows = np.asarray(matrix[start : start + block], dtype=np.float64)
        result[:, start : start + block] = scipy.linalg.cho_solve(
            factor, rows.T, check_finite=False
        )
    return result


def calibrate(
    columns,
    reference_slopes,
    actuators: int,
    rcond: float,
    store: CalibrationStore,
    key: str,
    *,
    batches,
    interaction_key: str | None = None,
    slaving=None,
    inverse=None,
    progress=None,
):
    """The reconstructor and reference slopes for a configuration, from the store if there.

    Parameters
    ----------
    columns, progress
        See `measure_interaction_matrix`.
    batches : callable
        ``batches()`` gives the batches of `measure_interaction_matrix` (called only when the
        matrix is measured, not when it comes from the store).
    reference_slopes : callable
        The slopes of a flat wavefront, ``reference_slopes()``.
    rcond : float
        Tikhonov regularisation relative to the largest singular value.
    key : str
        Store key of the reconstructor: the engine and `SimulationConfig.calibration_key`.
    interaction_key : str, optional
        Store key of the interaction matrix, which does not depend on the reconstructor's own
        choices (its regularisation, its slaving): a matrix already measured is inverted anew.
        Default: ``key``.
    slaving : sparse matrix (actuators x driven), optional
        The strokes of every actuator from those of the driven ones
        (`psisim.optics.deformable_mirror.slaving_matrix`): the driven actuators' reconstructor
        R_d is the inverse of the interaction matrix times it, M S, and the reconstructor S R_d.
    inverse : callable, optional
        ``inverse(matrix, rcond)``; `hcipy.inverse_tikhonov` (SVD) when not given.

    Returns
    -------
    reconstructor : ndarray, shape (actuators, slopes)
    reference_slopes : ndarray
    reused : bool
        Whether the reconstructor came from the store.
    """
    stored = store.load("reconstructor", key)
    if stored is not None:
        return stored["reconstructor"], stored["reference_slopes"], True
    reference = reference_slopes()
    interaction_key = interaction_key or key
    measured = store.load("interaction_matrix", interaction_key)
    if measured is not None:
        interaction = measured["interaction_matrix"]
    else:
        interaction = measure_interaction_matrix(columns, actuators, batches(), progress)
        store.save("interaction_matrix", interaction_key, interaction_matrix=interaction)
    reconstructor = invert_interaction(interaction, rcond, slaving, inverse)
    store.save("reconstructor", key, reconstructor=reconstructor, reference_slopes=reference)
    return reconstructor, reference, False


def invert_interaction(interaction: np.ndarray, rcond: float, slaving=None, inverse=None):
    """The reconstructor of an interaction matrix (see `calibrate` for ``slaving`` and
    ``inverse``): ``inverse(M, rcond)``, or with slaving S the driven actuators' inverse of
    M S, spread back to every actuator, S R_d."""
    invert = inverse or hcipy.inverse_tikhonov
    if slaving is None:
        return invert(interaction, rcond)
    driven = np.asarray((slaving.T @ interaction.T).T, dtype=interaction.dtype)  # M S, sparse S
    return np.asarray(slaving @ invert(driven, rcond), dtype=np.float32)
