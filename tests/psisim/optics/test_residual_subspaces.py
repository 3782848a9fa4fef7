"""Where the residual lives: each subspace's RMS against wavefronts whose content is known."""

import hcipy
import numpy as np
import pytest

from psidesign.definitions.documents import split_overrides
from psidesign.definitions.scenario import scenario_for
from psidesign.definitions.system import load_system
from psisim.config import simulation_config
from psisim.engines.assembly import pupil_of
from psisim.optics import pupils
from psisim.optics.pupil_modes import petal_modes
from psisim.optics.residual_subspaces import BANDS, ResidualSubspaces


@pytest.fixture(scope="module")
def tmt():
    """A small TMT pupil (64 px, 32 actuators): its 0.22 m spiders still cut six fragments."""
    system_overrides, _ = split_overrides(["dm.actuators_across=32", "wfs.pupil_px=64"])
    system = load_system("psi-red", system_overrides)
    config = simulation_config(system, scenario_for(system, None), 0.01)
    grid, aperture, modes = pupil_of(config)
    return config, grid, aperture, modes, ResidualSubspaces.of(config, grid, aperture, modes)


def _rms(modes, wavefront):
    return modes.rms(wavefront) * 1e9


def test_the_bands_add_up_to_the_residual(tmt):
    _, grid, _, modes, subspaces = tmt
    wavefront = np.random.default_rng(3).normal(size=grid.size) * 1e-7
    columns = subspaces.columns_of(wavefront)
    total = np.sqrt(sum(columns[band] ** 2 for band in BANDS))
    assert total == pytest.approx(_rms(modes, wavefront), rel=1e-9)


def test_a_petal_wavefront_is_all_petal_and_low_frequency(tmt):
    config, grid, aperture, modes, subspaces = tmt
    fragments = pupils.pupil_fragments(config, grid, aperture)
    assert fragments.shape[1] == 6
    petals = petal_modes(fragments, modes)
    assert petals.shape[0] == 5  # six pistons less the common one
    wavefront = 50e-9 * petals[0] - 30e-9 * petals[3]
    columns = subspaces.columns_of(wavefront)
    assert columns["petal_nm"] == pytest.approx(_rms(modes, wavefront), rel=1e-6)
    assert columns["tip_tilt_nm"] < 1e-6
    # A step at the spiders has power at every frequency, most of it low.
    assert columns["band_lowest_nm"] > columns["band_low_nm"] > columns["band_beyond_wfs_nm"]
    # Tip and tilt are not petals.
    assert subspaces.columns_of(1e-7 * modes.tip_tilt[0])["petal_nm"] < 1e-6


def test_segment_pistons(tmt):
    config, grid, _, modes, subspaces = tmt
    segments = pupils.segment_matrix(config, grid)
    pistons = np.random.default_rng(5).normal(size=segments.shape[1]) * 20e-9
    wavefront = np.asarray(segments @ pistons)
    columns = subspaces.columns_of(wavefront)
    # Grey pixels at the gaps mix two segments' pistons: measured 5.5% low at these 0.23 m
    # pixels on 1.44 m segments.
    assert columns["segment_piston_nm"] == pytest.approx(_rms(modes, wavefront), rel=0.1)


def test_the_outer_ring_of_a_disc_is_its_annulus():
    grid = hcipy.make_pupil_grid(256, 1.0)
    disc = np.asarray(hcipy.evaluate_supersampled(hcipy.make_circular_aperture(1.0), grid, 4))
    ring = pupils.outer_ring(grid, disc, 0.1)
    annulus = 1 - (0.4 / 0.5) ** 2
    assert np.sum(disc[ring]) / np.sum(disc) == pytest.approx(annulus, rel=0.03)
