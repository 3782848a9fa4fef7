"""The modal reconstructor: the DM's eigenmodes over the aperture, the modes kept, and the
inverse over them against the zonal one."""

import hcipy
import numpy as np
import pytest
import scipy.sparse

from psisim.control.calibration import tikhonov_inverse
from psisim.control.modal_reconstructor import (
    dm_eigenmodes,
    kept_modes,
    modal_inverse,
    mode_coefficients,
    scale_dm_modes,
)
from psisim.optics.pupil_modes import PupilModes

ACROSS = 12


@pytest.fixture(scope="module")
def mirror():
    grid = hcipy.make_pupil_grid(48, 1.0)
    aperture = hcipy.make_circular_aperture(1.0)(grid)
    basis = hcipy.make_gaussian_influence_functions(grid, ACROSS, 1.0 / ACROSS)
    influence = scipy.sparse.csr_matrix(basis.transformation_matrix)
    return influence, PupilModes(grid, aperture).weights


def _geometric(influence, weights):
    return (influence.T @ (scipy.sparse.diags(weights) @ influence)).toarray()


def test_the_modes_are_orthonormal_surfaces_from_low_orders_to_waffle(mirror):
    influence, weights = mirror
    modes, eigenvalues = dm_eigenmodes(influence, weights)
    geometric = _geometric(influence, weights)
    count = modes.shape[1]
    assert np.all(np.diff(eigenvalues) <= 0)
    # Unit RMS surface each, and orthogonal over the aperture.
    gram = modes.T @ geometric @ modes
    assert np.abs(gram - np.eye(count)).max() < 1e-6
    # The first mode is the smoothest, a dome (most of its surface is piston: 0.88 measured);
    # the waffle pattern lies in the last fifth of the modes.
    surface = influence @ modes[:, 0]
    assert abs(np.sum(weights * surface)) > 0.8 * np.sqrt(np.sum(weights * surface**2))
    rows, columns = np.indices((ACROSS, ACROSS)).reshape(2, -1)
    waffle = (-1.0) ** (rows + columns)
    coefficients = modes.T @ geometric @ waffle
    last_fifth = coefficients[int(0.8 * count) :]
    assert np.sum(last_fifth**2) > 0.8 * np.sum(coefficients**2)


def test_every_mode_kept_without_regularisation_is_the_zonal_least_squares_inverse(mirror):
    influence, weights = mirror
    modes, _ = dm_eigenmodes(influence, weights)
    rng = np.random.default_rng(3)
    interaction = rng.normal(size=(3 * ACROSS**2, ACROSS**2)).astype(np.float32)
    modal = modal_inverse(interaction, modes, 1e-7, 1.0, 0.0, tikhonov_inverse)
    zonal = np.linalg.pinv(interaction.astype(float))
    assert np.abs(modal - zonal).max() < 1e-3 * np.abs(zonal).max()


def test_the_cutoff_and_the_sensitivity_threshold_leave_modes_uncontrolled(mirror):
    influence, weights = mirror
    modes, _ = dm_eigenmodes(influence, weights)
    geometric = _geometric(influence, weights)
    rng = np.random.default_rng(5)
    # A sensor blind to mode 7 and that sees mode 20 at a twentieth of the others.
    seen = np.ones(modes.shape[1])
    seen[7], seen[20] = 0.0, 0.05
    coefficients_of = modes.T @ geometric  # modes' coefficients of an actuator vector
    interaction = rng.normal(size=(600, modes.shape[1])) * seen @ coefficients_of
    interaction = interaction.astype(np.float32)
    kept, modal = kept_modes(interaction, modes, 0.5, 0.2)
    assert kept.shape[1] == round(0.5 * modes.shape[1]) - 2
    assert modal.shape == (600, kept.shape[1])
    reconstructor = modal_inverse(interaction, modes, 1e-3, 0.5, 0.2, tikhonov_inverse)
    commanded = coefficients_of @ reconstructor  # (modes, slopes): what each mode gets
    largest = np.abs(commanded).max()
    assert np.abs(commanded[[7, 20]]).max() < 1e-5 * largest
    assert np.abs(commanded[round(0.5 * modes.shape[1]) :]).max() < 1e-5 * largest
    # What is kept is reconstructed: a kept mode's slopes give that mode back.
    mode = 3
    assert commanded[:, :] @ (interaction @ modes[:, mode]) == pytest.approx(
        np.eye(modes.shape[1])[mode], abs=2e-3
    )


def test_a_cutoff_outside_its_range_is_refused(mirror):
    influence, weights = mirror
    modes, _ = dm_eigenmodes(influence, weights)
    with pytest.raises(ValueError, match="cutoff"):
        kept_modes(np.ones((4, modes.shape[0]), np.float32), modes, 1.5, 0.0)


def test_scaling_the_dm_modes_scales_each_modes_part_of_every_command(mirror):
    influence, weights = mirror
    modes, eigenvalues = dm_eigenmodes(influence, weights)
    coefficients = mode_coefficients(modes, eigenvalues)
    assert np.abs(coefficients @ modes - np.eye(modes.shape[1])).max() < 1e-6
    rng = np.random.default_rng(9)
    reconstructor = rng.normal(size=(modes.shape[0], 50))
    factors = rng.uniform(0, 2, size=modes.shape[1])
    scaled = reconstructor.copy()
    scale_dm_modes(scaled, modes, eigenvalues, factors, columns=16)
    before, after = coefficients @ reconstructor, coefficients @ scaled
    assert after == pytest.approx(factors[:, None] * before, abs=1e-6 * np.abs(before).max())


def test_the_loop_over_every_mode_is_the_zonal_loop_and_a_cutoff_costs_fitting(tmp_path):
    from psidesign.definitions.documents import split_overrides
    from psidesign.definitions.scenario import scenario_for
    from psidesign.definitions.system import load_system
    from psisim.config import simulation_config
    from psisim.control.calibration import CalibrationStore
    from psisim.engines import fast

    store = CalibrationStore(tmp_path)
    small = ["dm.actuators_across=12", "wfs.pupil_px=24", "wfs.modulation_steps=8"]

    def residual(control):
        system_overrides, scenario_overrides = split_overrides([*small, *control])
        system = load_system("keck2", system_overrides)
        config = simulation_config(system, scenario_for(system, None, scenario_overrides), 0.2, 3)
        loop = fast.build(config, store)
        wfe = np.array([loop.step()["wfe_nm"] for _ in range(200)])
        return np.sqrt(np.mean(wfe[50:] ** 2))

    # Measured, seeds 1-3: every mode 0.9998-1.0003 of the zonal residual; half of them
    # 1.33-1.61 (the finer half's fitting).
    zonal = residual([])
    every = residual(["control.basis=modal"])
    half = residual(["control.basis=modal", "control.modal_cutoff=0.5"])
    assert every == pytest.approx(zonal, rel=0.01)
    assert half > 1.05 * zonal
