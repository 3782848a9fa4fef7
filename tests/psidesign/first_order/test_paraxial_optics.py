"""First-order optics: the Gaussian conjugate equations and their inverses."""

import astropy.units as u
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from psidesign.first_order import optics
from psidesign.first_order.relay import exit_pupil_distance_for_pupil_to_focus

focal_lengths = st.floats(min_value=100.0, max_value=1e5)  # mm
magnifications = st.floats(min_value=0.05, max_value=20.0)
exit_pupils = st.floats(min_value=0.5, max_value=1e3)  # m


@given(focal_lengths, magnifications)
def test_conjugates_satisfy_the_imaging_equation(focal_mm, magnification):
    f = focal_mm * u.mm
    s, s_prime = optics.conjugate_distances(f, magnification)
    assert (1 / s + 1 / s_prime).to_value(1 / u.mm) == pytest.approx(1 / focal_mm, rel=1e-12)
    assert (s_prime / s).to_value(u.one) == pytest.approx(magnification, rel=1e-12)
    assert optics.image_distance(f, s).to_value(u.mm) == pytest.approx(
        s_prime.to_value(u.mm), rel=1e-9
    )
    assert optics.object_distance(f, s_prime).to_value(u.mm) == pytest.approx(
        s.to_value(u.mm), rel=1e-9
    )


@given(focal_lengths, magnifications, exit_pupils)
def test_exit_pupil_for_a_pupil_position_inverts_the_pupil_image(focal_mm, m, exit_pupil_m):
    f = focal_mm * u.mm
    s, s_prime = optics.conjugate_distances(f, m)
    pupil_distance, _ = optics.pupil_image(f, s, exit_pupil_m * u.m, 15.0)
    recovered = exit_pupil_distance_for_pupil_to_focus(f, s, s_prime, s_prime - pupil_distance)
    assert recovered.to_value(u.m) == pytest.approx(exit_pupil_m, rel=1e-6)


@given(focal_lengths, magnifications)
def test_no_real_exit_pupil_puts_the_pupil_before_the_back_focal_plane(focal_mm, m):
    f = focal_mm * u.mm
    s, s_prime = optics.conjugate_distances(f, m)
    assert exit_pupil_distance_for_pupil_to_focus(f, s, s_prime, s_prime - 0.99 * f) is None


def test_pupil_image_tends_to_the_telecentric_limit():
    f, s, n = 2700 * u.mm, 4050 * u.mm, 15.0
    distance_inf, diameter_inf = optics.pupil_image(f, s, np.inf * u.m, n)
    assert distance_inf == f
    assert diameter_inf.to_value(u.mm) == pytest.approx(180.0)
    distance_far, diameter_far = optics.pupil_image(f, s, 1e9 * u.m, n)
    assert distance_far.to_value(u.mm) == pytest.approx(2700.0, rel=1e-6)
    assert diameter_far.to_value(u.mm) == pytest.approx(180.0, rel=1e-6)


@given(st.floats(min_value=100, max_value=1e4), st.floats(1, 100), st.floats(0, 100), exit_pupils)
def test_unvignetted_field_inverts_the_beam_footprint(distance_mm, n, field_mm, exit_pupil_m):
    footprint = optics.beam_footprint(distance_mm * u.mm, n, field_mm * u.mm, exit_pupil_m * u.m)
    field = optics.unvignetted_field(footprint, distance_mm * u.mm, n, exit_pupil_m * u.m)
    assert field.to_value(u.mm) == pytest.approx(field_mm, rel=1e-9, abs=1e-9)


def test_tmt_f15_plate_scale():
    # 206265 arcsec / (15 x 30 m) = 0.4584 arcsec/mm
    scale = optics.plate_scale(30 * u.m, 15)
    assert scale.to_value(u.arcsec / u.mm) == pytest.approx(0.458366, rel=1e-5)
