"""The PSI-Red DM and relay against the numbers of paper section 2.2 and Table 3."""

import math

import astropy.units as u
import pytest

from psidesign.definitions.system import load_system
from psidesign.first_order.design import design_first_order
from psidesign.first_order.relay import design_dm, design_ellipse


@pytest.fixture(scope="module")
def psi_red():
    return design_first_order(load_system("psi-red"))


def test_dm_pupil_and_projected_pitch(psi_red):
    assert psi_red.dm.pupil_diameter.to_value(u.mm) == pytest.approx(180.0)
    assert psi_red.dm.projected_actuator_pitch.to_value(u.m) == pytest.approx(0.25)


def test_ellipse_first_order_matches_the_paper(psi_red):
    relay = psi_red.relay
    assert relay.focal_length.to_value(u.mm) == pytest.approx(2700.0)
    assert relay.object_distance.to_value(u.mm) == pytest.approx(4050.0)
    assert relay.image_distance.to_value(u.mm) == pytest.approx(8100.0)
    assert relay.output_f_number == pytest.approx(30.0)
    assert relay.pupil_image_distance.to_value(u.m) == pytest.approx(2.7)
    assert relay.pupil_image_diameter.to_value(u.mm) == pytest.approx(180.0)


def test_pupil_to_focus_first_order_and_the_papers_value(psi_red):
    relay = psi_red.relay
    # First order with the exit pupil at infinity: 8.1 m - 2.7 m, not the paper's 5.1 m.
    assert relay.pupil_to_focus.to_value(u.m) == pytest.approx(5.4)
    assert relay.reference_pupil_to_focus.to_value(u.m) == pytest.approx(5.1)
    # The exit pupil that gives 5.1 m: pupil image at 3.0 m, so the pupil object is at
    # 1 / (1/2.7 - 1/3.0) = 27 m before the ellipse, 27 - 4.05 = 22.95 m before the focus.
    assert relay.exit_pupil_distance_for_reference.to_value(u.m) == pytest.approx(22.95)
    # With that exit pupil the pupil image shrinks to f E / (N (s + E - f)) = 170 mm.
    assert relay.pupil_image_diameter_for_reference.to_value(u.mm) == pytest.approx(
        2700 * 22950 / (15 * (4050 + 22950 - 2700))
    )


def test_finite_exit_pupil_from_the_definition_moves_the_pupil_image():
    system = load_system("psi-red", ["telescope.exit_pupil_distance=22.95 m"])
    relay = design_first_order(system).relay
    assert relay.pupil_image_distance.to_value(u.m) == pytest.approx(3.0)
    assert relay.pupil_to_focus.to_value(u.m) == pytest.approx(5.1)


def test_beam_footprint_matches_the_relay_optic_of_table_3(psi_red):
    relay = psi_red.relay
    # 4050 mm / 15 = 270 mm per field point, plus the 10 arcsec field (21.8 mm at 0.4584"/mm).
    assert relay.field_diameter.to_value(u.mm) == pytest.approx(10 / 0.458366, rel=1e-5)
    assert relay.beam_footprint.to_value(u.mm) == pytest.approx(270 + 10 / 0.458366, rel=1e-5)
    assert relay.beam_footprint < relay.optic_diameter
    # The 0.3 m optic passes (300 - 270) mm x 0.4584 arcsec/mm = 13.75 arcsec unvignetted.
    assert relay.unvignetted_fov.to_value(u.arcsec) == pytest.approx(30 * 0.458366, rel=1e-5)


def test_requirements_pass_for_the_paper_design(psi_red):
    checks = {check.name: check for check in psi_red.requirements}
    assert set(checks) == {
        "shortest wavelength all warm coatings serve",
        "longest wavelength all warm coatings serve",
        "warm surfaces before the science instrument",
        "projected actuator pitch on M1",
        "unvignetted field of view",
        "WFS pixels per actuator across the pupil",
    }
    assert all(check.passed for check in checks.values())
    # Section 2.5: "The PSI-Red relay adds only two warm reflective optics" against MIRAO's four,
    # after the same three telescope mirrors.
    surfaces = checks["warm surfaces before the science instrument"]
    assert (surfaces.achieved, surfaces.required) == (3 + 2, "< 7 (mirao's)")
    # The paper's "ideally 0.5-14 um", met by protected silver (0.45-25 um) on every surface.
    assert checks["shortest wavelength all warm coatings serve"].achieved == pytest.approx(0.45)
    assert checks["longest wavelength all warm coatings serve"].achieved == pytest.approx(25)
    assert psi_red.system.requirements.light_division.startswith("long-pass dichroic")


def test_a_gold_mirror_fails_the_broad_wavelength_requirement(definition_copy):
    """Gold reflects poorly below ~0.6 um: one gold fold in the beam and the relay no longer
    serves 0.5 um, whatever the other coatings."""
    gold = (
        '[coatings.gold]\nemissivity = "2 %"\nusable_from = "0.6 um"\nusable_to = "25 um"\n\n'
        '[[surfaces]]\nname = "DM"'
    )
    path = definition_copy(replace={'[[surfaces]]\nname = "DM"': gold})
    text = path.read_text().replace(
        'name = "DM"\ngroup = "relay"\ncoating = "paper-warm"',
        'name = "DM"\ngroup = "relay"\ncoating = "gold"',
    )
    path.write_text(text)
    checks = {check.name: check for check in design_first_order(load_system(path)).requirements}
    shortest = checks["shortest wavelength all warm coatings serve"]
    assert shortest.achieved == pytest.approx(0.6) and not shortest.passed
    assert checks["longest wavelength all warm coatings serve"].passed


def test_as_many_warm_surfaces_as_mirao_fails(definition_copy):
    fold = '[[surfaces]]\nname = "fold"\ngroup = "relay"\ncoating = "paper-warm"\n'
    fold += 'temperature = "275 K"\n\n'
    path = definition_copy(replace={"[requirements]": f"{fold}{fold}[requirements]"})
    checks = {check.name: check for check in design_first_order(load_system(path)).requirements}
    surfaces = checks["warm surfaces before the science instrument"]
    assert surfaces.achieved == 7 and not surfaces.passed


def test_what_if_128_actuators():
    design = design_first_order(load_system("psi-red", ["dm.actuators_across=128"]))
    assert design.dm.pupil_diameter.to_value(u.mm) == pytest.approx(192.0)
    assert design.relay.focal_length.to_value(u.mm) == pytest.approx(192 * 15)
    assert design.dm.projected_actuator_pitch.to_value(u.m) == pytest.approx(30 / 128)
    checks = {check.name: check for check in design.requirements}
    # 156 px over 128 actuators is 1.22 px/actuator: no longer about 30% oversampled.
    assert not checks["WFS pixels per actuator across the pupil"].passed
    assert checks["projected actuator pitch on M1"].passed


def test_coarser_dm_fails_the_pitch_requirement():
    design = design_first_order(
        load_system("psi-red", ["dm.actuators_across=100", "wfs.pupil_px=130"])
    )
    checks = {check.name: check for check in design.requirements}
    assert checks["projected actuator pitch on M1"].achieved == pytest.approx(0.3)
    assert not checks["projected actuator pitch on M1"].passed
    assert checks["WFS pixels per actuator across the pupil"].passed


def test_small_relay_optic_fails_the_field_requirement():
    design = design_first_order(load_system("psi-red", ["relay.optic_diameter=0.28 m"]))
    checks = {check.name: check for check in design.requirements}
    assert checks["unvignetted field of view"].achieved == pytest.approx(10 * 0.458366, rel=1e-5)
    assert not checks["unvignetted field of view"].passed


def test_keck_has_no_ellipse_and_no_dm_size():
    system = load_system("keck2")
    dm = design_dm(system)
    assert dm.pupil_diameter is None
    assert dm.projected_actuator_pitch.to_value(u.m) == pytest.approx(10.95 / 21)
    assert design_ellipse(system, dm) is None
    assert math.isinf(system.telescope.exit_pupil_distance.value)


def test_a_surface_of_unknown_range_fails_the_wavelength_requirement(definition_copy):
    path = definition_copy(replace={'coating = "paper-primary"': 'emissivity = "4 %"'})
    checks = {check.name: check for check in design_first_order(load_system(path)).requirements}
    shortest = checks["shortest wavelength all warm coatings serve"]
    assert not shortest.passed and shortest.achieved is None
    assert "M1 states no usable range" in shortest.required
    assert checks["warm surfaces before the science instrument"].passed
