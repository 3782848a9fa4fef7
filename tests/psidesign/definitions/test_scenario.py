"""Scenarios: built-ins, multi-layer profiles, overrides and bad input."""

import astropy.units as u
import numpy as np
import pytest

from psidesign.definitions.scenario import load_scenario, scenario_for
from psidesign.definitions.system import load_system
from psidesign.errors import DesignError
from psisim.disturbances.aberrations import (
    Aberrations,
    StaticErrors,
    power_law_screen,
    segment_pistons,
)

LAYERS = """
name = "two-layer"
description = "a test profile"
duration = "1 s"
seed = 1
[atmosphere]
seeing = "0.6 arcsec"
[[atmosphere.layers]]
fraction = 0.7
wind_speed = "5 m/s"
[[atmosphere.layers]]
fraction = 0.3
wind_speed = "20 m/s"
wind_direction = "90 deg"
[guide_star]
magnitude = 6
"""


def test_builtin_scenarios_are_the_papers():
    keck = scenario_for(load_system("keck2"), None)
    assert keck.name == "keck-validation" and keck.duration == 594 * u.s
    assert keck.aberrations.segment_piston_rms_on_primary == 120 * u.nm
    assert keck.atmosphere.seeing == 0.66 * u.arcsec
    assert keck.atmosphere.layers[0].wind_speed == 8.8 * u.m / u.s
    demo = scenario_for(load_system("psi-red"), None)
    assert (demo.name, demo.duration, demo.guide_star.magnitude) == ("psi-red-demo", 30 * u.s, 5)
    assert demo.atmosphere.outer_scale == 80 * u.m and demo.atmosphere.tip_tilt_removed


def test_multi_layer_profile(tmp_path):
    path = tmp_path / "layers.toml"
    path.write_text(LAYERS)
    scenario = load_scenario(path)
    assert [layer.fraction for layer in scenario.atmosphere.layers] == [0.7, 0.3]
    expected = (0.7 * 5 ** (5 / 3) + 0.3 * 20 ** (5 / 3)) ** (3 / 5)
    assert scenario.atmosphere.equivalent_wind_speed.to_value(u.m / u.s) == pytest.approx(expected)
    bad = tmp_path / "bad.toml"
    bad.write_text(LAYERS.replace("fraction = 0.3", "fraction = 0.4"))
    with pytest.raises(DesignError, match=r"fractions add up to 1\.1"):
        load_scenario(bad)


def test_overrides_and_bad_values():
    scenario = load_scenario("psi-red-demo", ["atmosphere.seeing=0.8 arcsec", "duration=2 s"])
    assert scenario.atmosphere.seeing == 0.8 * u.arcsec and scenario.duration == 2 * u.s
    for override, message in (
        ("duration=-1 s", "positive time"),
        ("atmosphere.seeing=0.5", "expected an angle"),
        ("guide_star.colour=red", "unknown key 'colour'"),
        ("seed=-3", "whole number"),
    ):
        with pytest.raises(DesignError, match=message):
            load_scenario("psi-red-demo", [override])
    with pytest.raises(DesignError, match="unknown scenario 'nope'"):
        load_scenario("nope")


def test_segment_pistons_have_exactly_the_requested_rms():
    pistons = segment_pistons(36, 120e-9, np.random.default_rng(1))
    assert abs(pistons.mean()) < 1e-20
    assert np.sqrt(np.mean(pistons**2)) == pytest.approx(120e-9, rel=1e-12)
    # HCIPy's Keck pupil has 37 segments, the central one hidden behind the secondary: the RMS
    # is that of the 36 the light meets.
    visible = np.arange(37) > 0
    pistons = segment_pistons(37, 120e-9, np.random.default_rng(1), visible)
    assert pistons[0] == 0 and abs(pistons.mean()) < 1e-20
    assert np.sqrt(np.mean(pistons[1:] ** 2)) == pytest.approx(120e-9, rel=1e-12)


def test_power_law_screen_slope_and_peak_to_valley():
    # A 2-D spectrum ~ f^-3 has a structure function ~ r^(3 - 2) = r: D(8 px) / D(2 px) = 4.
    rng = np.random.default_rng(2)
    screens = np.array([power_law_screen((64, 64), -3, rng) for _ in range(40)])

    def structure(shift):
        return np.mean((screens[:, :, shift:] - screens[:, :, :-shift]) ** 2)

    assert structure(8) / structure(2) == pytest.approx(4, rel=0.3)

    errors = StaticErrors(phase_peak_to_valley=300e-9, phase_psd_exponent=-2.0, phase_refresh=0.5)
    grid_shape = type("Grid", (), {"shape": (32, 32), "size": 1024})()
    aperture = np.ones(1024)
    aberrations = Aberrations(errors, grid_shape, aperture, None, np.random.default_rng(3))
    first = aberrations.wavefront(0.001)
    assert np.ptp(first) == pytest.approx(300e-9)
    assert np.array_equal(aberrations.wavefront(0.4), first)  # not yet refreshed
    assert not np.array_equal(aberrations.wavefront(0.501), first)  # refreshed at 0.5 s
