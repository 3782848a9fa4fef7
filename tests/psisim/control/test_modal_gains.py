"""Modal gains set in the reconstructor: each named mode's part of every command scaled by its
factor, the rest of the commands untouched."""

import hcipy
import numpy as np
import pytest

from psisim.control.modal_gains import scale_modes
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
