"""Emissivity, throughput and thermal background (paper section 2.5)."""

import math

import astropy.units as u
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from psidesign.definitions.system import load_system
from psidesign.errors import DesignError
from psidesign.thermal import emissivity as physics
from psidesign.thermal.bands import BANDS, Band, parse_band
from psidesign.thermal.warm_optics import analyse_warm_optics, time_ratios

# CODATA 2018 exact SI constants, for the hand calculation of the Planck law.
H, C, K = 6.62607015e-34, 299792458.0, 1.380649e-23


def _warm(name, bands=("L", "M", "N")):
    return analyse_warm_optics(load_system(name), [BANDS[b] for b in bands])


def test_the_papers_totals_and_time_ratio_exactly():
    psi_red, mirao = _warm("psi-red"), _warm("mirao")
    assert psi_red.emissivity_sum == 0.12
    assert mirao.emissivity_sum == 0.16
    assert (psi_red.warm_relay_optics, mirao.warm_relay_optics) == (2, 4)
    assert time_ratios(psi_red, mirao).first_order_sum == 0.75


def test_throughput_and_cascade_of_the_paper_designs():
    psi_red, mirao = _warm("psi-red"), _warm("mirao")
    assert psi_red.throughput == pytest.approx(0.96 * 0.98**4, rel=1e-12)
    assert mirao.throughput == pytest.approx(0.96 * 0.98**6, rel=1e-12)
    ratio = time_ratios(psi_red, mirao).with_throughput
    expected = ((1 - 0.96 * 0.98**4) / (0.96 * 0.98**4) ** 2) / (
        (1 - 0.96 * 0.98**6) / (0.96 * 0.98**6) ** 2
    )
    assert ratio == pytest.approx(expected, rel=1e-12)
    assert ratio < 0.75  # the throughput difference favours PSI-Red further


emissivity_lists = st.lists(st.floats(0.0, 1.0), min_size=1, max_size=12)


@given(emissivity_lists)
def test_cascade_is_one_minus_throughput_and_never_above_the_sum(emissivities):
    cascade = physics.emissivity_cascade(np.array(emissivities))
    assert cascade == pytest.approx(1 - physics.throughput(np.array(emissivities)), abs=1e-12)
    assert cascade <= physics.emissivity_sum(np.array(emissivities)) + 1e-12


@given(st.lists(st.floats(0.0, 0.05), min_size=1, max_size=12))
def test_cascade_equals_the_sum_to_first_order(emissivities):
    total = physics.emissivity_sum(np.array(emissivities))
    cascade = physics.emissivity_cascade(np.array(emissivities))
    # The difference is second order: at most the sum of the pairwise products, < total^2 / 2
    # (and never negative beyond round-off).
    difference = total - cascade
    assert -1e-9 * total <= difference <= total**2 / 2 + 1e-9 * total


def test_planck_photon_radiance_against_a_hand_calculation():
    wavelength, temperature = 3.8e-6, 275.0
    planck = 2 * H * C**2 / wavelength**5 / math.expm1(H * C / (wavelength * K * temperature))
    photons = planck / (H * C / wavelength) * 1e-6  # per um instead of per m
    computed = physics.photon_radiance(temperature * u.K, wavelength * u.m)
    assert computed.to_value(u.photon / (u.s * u.m**2 * u.sr * u.um)) == pytest.approx(
        photons, rel=1e-10
    )


def test_narrow_band_background_is_emissivity_times_planck_times_etendue():
    band = Band("narrow", 3.799 * u.um, 3.801 * u.um)
    result = physics.band_background(
        [physics.Emissivity.constant(0.04)], [275.0] * u.K, band, 30 * u.m
    )
    radiance = physics.photon_radiance(275 * u.K, 3.8 * u.um)
    area = np.pi / 4 * (30 * u.m) ** 2
    expected = (0.04 * radiance * 0.002 * u.um * area * u.arcsec**2).to_value(u.photon / u.s)
    assert result.photons_per_arcsec2 == pytest.approx(expected, rel=1e-6)
    element = ((3.8 * u.um / (30 * u.m)).to_value(u.one)) ** 2 * u.sr
    assert result.photons_per_lambda_d == pytest.approx(
        expected * (element / u.arcsec**2).to_value(u.one), rel=1e-5
    )
    # A single surface: nothing after it, so the cascade and the sum agree.
    assert result.photons_per_arcsec2 == pytest.approx(result.photons_per_arcsec2_sum)


def test_band_backgrounds_agree_with_the_emissivity_totals():
    # All surfaces at one temperature with constant emissivities: every band's background ratio
    # must reproduce the ratio computed from the cascade emissivities and throughputs.
    ratios = time_ratios(_warm("psi-red"), _warm("mirao"))
    for value in ratios.by_band.values():
        assert value == pytest.approx(ratios.with_throughput, rel=1e-9)
    psi_red = _warm("psi-red")
    for band in psi_red.bands.values():
        assert band.photons_per_arcsec2 < band.photons_per_arcsec2_sum
        assert band.photons_per_arcsec2 / band.photons_per_arcsec2_sum == pytest.approx(
            psi_red.emissivity_cascade / psi_red.emissivity_sum, rel=1e-9
        )


def test_thermal_background_rises_steeply_from_l_to_n():
    bands = _warm("psi-red", ("K", "L", "M", "N")).bands
    per_um = [
        b.photons_per_arcsec2 / (b.band.wavelength_max - b.band.wavelength_min).value
        for b in bands.values()
    ]
    assert per_um == sorted(per_um)
    assert per_um[0] < 1e-3 * per_um[1]  # K is not background limited by a 275 K telescope


def test_wavelength_dependent_emissivity(definition_copy):
    curve = 'emissivity = { wavelengths = ["3 um", "12 um"], values = [0.02, 0.08] }'
    path = definition_copy(replace={'coating = "paper-primary"': curve})
    warm = analyse_warm_optics(load_system(path), [BANDS["L"], BANDS["N"]])
    # The emissivity is read at the first band's centre, 3.8 um: 0.02 + 0.06 x 0.8 / 9.
    assert warm.emissivities[0] == pytest.approx(0.02 + 0.06 * 0.8 / 9)
    # Band means of a linear curve are its values at the band centres, plus 4 x 2% for the rest.
    assert warm.bands["L"].emissivity_sum == pytest.approx(0.02 + 0.06 * 0.8 / 9 + 0.08)
    assert warm.bands["N"].emissivity_sum == pytest.approx(0.02 + 0.06 * 8 / 9 + 0.08)


def test_bands():
    assert parse_band("L") == BANDS["L"]
    custom = parse_band("Lp=3400-4100 nm")
    assert custom.name == "Lp"
    assert custom.wavelength_min.to_value(u.um) == pytest.approx(3.4)
    for bad in ("Q", "X=4-3 um", "X=3-4 kg", "X=3-4"):
        with pytest.raises(DesignError, match="--band"):
            parse_band(bad)
