"""What is set in the reconstructor beyond the inverse: modal gains (each named mode's part of
every command scaled by its factor, the rest untouched) and slaved actuators (following the mean
of their driven neighbours)."""

import hcipy
import numpy as np
import pytest

from psisim.control.calibration import CalibrationStore, calibrate, tikhonov_inverse
from psisim.control.modal_gains import scale_modes
from psisim.optics.deformable_mirror import actuator_cells, illuminated_fraction, slaving_matrix
from psisim.optics.pupil_modes import PupilModes


@pytest.fixture(scope="module")
def mirror():
    grid = hcipy.make_pupil_grid(48, 1.0)
    aperture = hcipy.make_circular_aperture(1.0)(grid)
    influence = hcipy.make_gaussian_influence_functions(grid, 12, 1.0 / 12)
    matrix = np.asarray(influence.transformation_matrix.toarray())
    modes = PupilModes(grid, aperture)
    return grid, modes, matrix


def _coefficients(influence, modes, shapes, commands):
    """The modes' coefficients in the surfaces of ``commands`` (actuators x slopes)."""
    overlap = (influence.T @ (modes.weights[:, None] * shapes.T)).T
    return overlap @ commands


def test_each_mode_is_scaled_by_its_factor_and_the_rest_kept(mirror):
    grid, modes, influence = mirror
    rng = np.random.default_rng(2)
    reconstructor = rng.normal(size=(influence.shape[1], 30))
    defocus = np.asarray(grid.x**2 + grid.y**2)
    shapes = np.array([*modes.tip_tilt, defocus - np.sum(modes.weights * defocus)])
    factors = np.array([0.0, 0.0, 2.5])
    scaled = reconstructor.copy()
    scale_modes(scaled, influence, modes.weights, shapes, factors)
    before = _coefficients(influence, modes, shapes, reconstructor)
    after = _coefficients(influence, modes, shapes, scaled)
    assert after == pytest.approx(factors[:, None] * before, abs=1e-9 * np.abs(before).max())
    # What changed lies in the modes' actuator patterns only: a factor of 1 changes nothing.
    unchanged = reconstructor.copy()
    scale_modes(unchanged, influence, modes.weights, shapes, np.ones(3))
    assert np.abs(unchanged - reconstructor).max() < 1e-12 * np.abs(reconstructor).max()


def test_slaved_actuators_follow_their_driven_neighbours(mirror, tmp_path):
    grid, modes, influence = mirror
    cells = actuator_cells(influence, grid, 12, 1.0)
    assert len(np.unique(cells)) == influence.shape[1]  # one cell each
    fraction = illuminated_fraction(influence, modes.weights > 0)
    valid = fraction >= 0.5
    assert 0 < np.count_nonzero(~valid) < np.count_nonzero(valid)
    slaving = slaving_matrix(cells, valid, 12)
    # Every slaved actuator with a driven neighbour follows their mean; the driven, themselves.
    sums = np.asarray(slaving.sum(axis=1)).ravel()
    assert np.all(sums[valid] == 1) and np.all((sums[~valid] == 1) | (sums[~valid] == 0))
    rng = np.random.default_rng(4)
    interaction = rng.normal(size=(200, influence.shape[1])).astype(np.float32)
    reconstructor, _, _ = calibrate(
        lambda indices: interaction[:, indices],
        lambda: np.zeros(200),
        influence.shape[1],
        1e-3,
        CalibrationStore(tmp_path),
        "slaved",
        batches=lambda: [np.arange(influence.shape[1])],
        slaving=slaving,
        inverse=tikhonov_inverse,
    )
    commands = reconstructor @ rng.normal(size=200)
    assert commands == pytest.approx(slaving @ commands[valid], rel=1e-5, abs=1e-6)
    # The driven actuators' commands are the regularised inverse of M S, not of M.
    driven = tikhonov_inverse((slaving.T @ interaction.T).T.astype(np.float32), 1e-3)
    assert reconstructor[valid] == pytest.approx(driven, rel=1e-4, abs=1e-6)
