"""The sky's rotation on a pupil-tracking instrument: parallactic angles of an observation."""

import astropy.units as u
import numpy as np
import pytest
from astropy.coordinates import TETE, AltAz, SkyCoord
from astropy.time import Time
from astropy.utils import iers

from psidesign.definitions.system import load_system
from psidesign.errors import DesignError
from psisim.observing.sky_rotation import observation_epochs, parallactic_angle

#: Theta Hya, the Keck II validation's star (SIMBAD: 09 14 21.86 +02 18 51.4, ICRS).
THETA_HYA = SkyCoord("09h14m21.86s", "+02d18m51.4s")
#: The night of the validation, 26 December 2020 (HST), about local midnight.
NIGHT = Time("2020-12-27T10:00:00")


def test_the_formula_is_the_hand_computed_angle():
    # H = +1 h, delta = -10 deg, phi = 19.8264 deg, by hand: sin 15 = 0.258819,
    # tan phi cos delta - sin delta cos 15 = 0.360524 * 0.984808 + 0.173648 * 0.965926 = 0.522778,
    # q = atan(0.258819 / 0.522778) = 26.34 deg (west of the meridian: positive).
    q = parallactic_angle(1 * u.hourangle, -10 * u.deg, 19.8264 * u.deg)
    assert q.to_value(u.deg) == pytest.approx(26.34, abs=0.01)
    assert parallactic_angle(-1 * u.hourangle, -10 * u.deg, 19.8264 * u.deg) == -q


def test_at_the_transit_the_angle_is_zero_south_of_the_zenith_and_turns_at_its_rate():
    keck = load_system("keck2").site
    hour = 1 / 60  # one minute of hour angle either side of the transit
    epochs = observation_epochs(THETA_HYA, keck.location(), NIGHT, [-hour, 0, hour] * u.hourangle)
    assert epochs.hour_angle[1].to_value(u.hourangle) == pytest.approx(0, abs=1e-6)
    assert epochs.parallactic_angle[1].to_value(u.deg) == pytest.approx(0, abs=1e-4)
    # Transit at 03:11 HST (13:11 UT): the star's RA 9.24 h against the local sidereal time.
    assert abs((epochs.times[1] - Time("2020-12-27T13:11:26")).to_value(u.s)) < 60
    phi, delta = keck.latitude, epochs.declination[1]
    rate = np.cos(phi) / (np.cos(delta) * np.sin(phi - delta))  # dq/dH at the transit
    measured = np.diff(epochs.parallactic_angle.to_value(u.deg)) / (15 * hour)
    assert measured == pytest.approx(rate.value, rel=1e-3)
    north = SkyCoord(THETA_HYA.ra, 40 * u.deg)  # passes north of the zenith
    turned = observation_epochs(north, keck.location(), NIGHT, [0] * u.hourangle)
    assert abs(turned.parallactic_angle[0].to_value(u.deg)) == pytest.approx(180, abs=1e-4)


def test_the_angles_are_astropys_position_angle_of_the_zenith():
    # Independently of the formula: the position angle at the star of the zenith's direction,
    # both in the apparent frame of date (in ICRS the pole of 2000 would turn it by 0.08 deg).
    location = load_system("psi-red").site.location()
    epochs = observation_epochs(THETA_HYA, location, NIGHT, np.linspace(-3, 3, 7) * u.hourangle)
    with iers.conf.set_temp("auto_download", False):
        frame = TETE(obstime=epochs.times, location=location)
        zenith = SkyCoord(
            alt=90 * u.deg, az=0 * u.deg, frame=AltAz(obstime=epochs.times, location=location)
        )
        angle = THETA_HYA.transform_to(frame).position_angle(zenith.transform_to(frame))
    expected = angle.wrap_at(180 * u.deg).to_value(u.deg)
    assert epochs.parallactic_angle.to_value(u.deg) == pytest.approx(expected, abs=0.02)
    assert epochs.rotation.to_value(u.deg) == pytest.approx(expected[-1] - expected[0], abs=0.05)


def test_hour_angles_beyond_half_a_day_are_refused():
    location = load_system("keck2").site.location()
    with pytest.raises(DesignError, match="expected -12 to \\+12 h"):
        observation_epochs(THETA_HYA, location, NIGHT, [0, 13] * u.hourangle)
