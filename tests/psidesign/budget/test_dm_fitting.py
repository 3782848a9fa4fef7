"""The DM's own fitting error (`psidesign.budget.dm_fitting`): bounds, scaling, self-consistency.
Its agreement with psisim's least-squares fit on Keck II's pupil is in
tests/psisim/studies/test_breakdown.py."""

import math

import numpy as np
import pytest

from psidesign.budget import dm_fitting, turbulence
from psidesign.budget.error_budget import compute_budget
from psidesign.budget.residual_psd import make_grid
from psidesign.definitions.scenario import scenario_for
from psidesign.definitions.system import load_system
from psidesign.errors import DesignError

PSI_RED = dict(pitch=0.25, r0=0.2021, outer_scale=80.0, diameter=30.0)


@pytest.mark.parametrize("coupling", [0.05, 0.15, 0.3])
def test_a_gaussian_mirror_leaves_more_than_the_ideal_square_band(coupling):
    """No mirror of the band leaves less than the turbulence outside it (kappa = 0.231). A
    Gaussian one leaves more: the replicas of its actuator grid print through what it fits, most
    for the narrowest influence (at 5% coupling PSI-Red's large scales, with L0 = 80 m, print
    through as kappa 1.6; at 15%, 0.28, Hudgin's value)."""
    p = PSI_RED
    variance = dm_fitting.residual_variance(p["pitch"], coupling, p["r0"], p["outer_scale"], 30.0)
    ideal = turbulence.square_band_residual_variance(p["r0"], p["outer_scale"], 0.5 / p["pitch"])
    assert variance > ideal
    if coupling == 0.15:
        assert variance / (p["pitch"] / p["r0"]) ** (5 / 3) == pytest.approx(0.28, abs=0.02)


def test_wider_influence_functions_fit_the_turbulence_better_up_to_a_point():
    """More coupling smooths the print-through of the actuator grid: 5% to 15% to 30% coupling
    leaves less and less."""
    p = PSI_RED
    values = [
        dm_fitting.residual_variance(p["pitch"], c, p["r0"], p["outer_scale"], 30.0)
        for c in (0.05, 0.15, 0.3)
    ]
    assert values[0] > values[1] > values[2]


def test_the_fitting_error_scales_as_r0_to_the_minus_five_thirds():
    """For Kolmogorov turbulence every spectrum is proportional to r0^(-5/3)."""
    variances = [dm_fitting.residual_variance(0.25, 0.15, r0, math.inf, 30.0) for r0 in (0.1, 0.2)]
    assert variances[0] / variances[1] == pytest.approx(2 ** (5 / 3), rel=1e-9)


def test_the_spectrum_integrates_to_the_variance():
    """The per-frequency residual (what the contrast curve is made of) summed over a wide grid is
    the band's sum over the replicas, within 2% (the grid stops at 4 times the band's edge and
    adds the square band's turbulence beyond)."""
    p = PSI_RED
    model = type("Model", (), {"diameter": 30.0, "cutoff": 0.5 / p["pitch"]})
    grid = make_grid(model, extent=4.0)
    spectrum = dm_fitting.residual_psd(
        grid.fx, grid.fy, p["pitch"], 0.15, p["r0"], p["outer_scale"], 30.0
    )
    beyond = turbulence.square_band_residual_variance(p["r0"], p["outer_scale"], 2 / p["pitch"])
    summed = grid.integrate(spectrum) + beyond
    expected = dm_fitting.residual_variance(p["pitch"], 0.15, p["r0"], p["outer_scale"], 30.0)
    assert summed == pytest.approx(expected, rel=0.02)
    assert np.all(spectrum >= -1e-9 * spectrum.max())


def _fitting(overrides=()):
    system = load_system("psi-red", overrides)
    budget = compute_budget(system, scenario_for(system, None))
    return next(term for term in budget.terms if term.name == "DM fitting")


def test_a_coefficient_in_the_definition_overrides_the_mirror_s_own():
    given = _fitting(["budget.fitting_coefficient=0.28"]).wfe_nm
    r0 = 0.98 * 500e-9 / (0.5 / 206264.806)
    assert given == pytest.approx(math.sqrt(0.28 * (0.25 / r0) ** (5 / 3)) * 500 / (2 * math.pi))
    own = _fitting()
    assert own.wfe_nm != pytest.approx(given, rel=1e-3)
    assert "coupling 0.15" in own.formula


@pytest.mark.parametrize("coupling", ["0", "1"])
def test_a_coupling_outside_zero_to_one_is_refused(coupling):
    with pytest.raises(DesignError, match="coupling"):
        load_system("psi-red", [f"dm.coupling={coupling}"])
    with pytest.raises(ValueError, match="coupling"):
        dm_fitting.influence_sigma(0.25, float(coupling))


def test_a_modal_reconstructor_keeping_fewer_modes_leaves_the_turbulence_between_the_bands():
    """Keeping half the DM's modes controls the band of pitch d / sqrt(0.5): the fitting term
    adds the turbulence between that band and the DM's, as an ideal square band would leave it,
    and the aliasing is read at the wider pitch."""
    zonal = _fitting()
    modal = _fitting(["control.basis=modal", "control.modal_cutoff=0.5"])
    p = PSI_RED
    between = turbulence.square_band_residual_variance(
        p["r0"], p["outer_scale"], math.sqrt(0.5) * 0.5 / p["pitch"]
    ) - turbulence.square_band_residual_variance(p["r0"], p["outer_scale"], 0.5 / p["pitch"])
    expected = math.hypot(zonal.wfe_nm, math.sqrt(between) * 500 / (2 * math.pi))
    assert modal.wfe_nm == pytest.approx(expected, rel=1e-4)  # r0 rounded in PSI_RED
    system = load_system("psi-red", ["control.basis=modal", "control.modal_cutoff=0.5"])
    terms = compute_budget(system, scenario_for(system, None)).terms
    aliasing = next(t for t in terms if t.name == "WFS aliasing")
    assert f"d_r = {0.25 / math.sqrt(0.5):.3f} m" in aliasing.formula
