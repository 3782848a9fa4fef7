"""The sky's rotation on a pupil-tracking instrument of an alt-azimuth telescope.

An instrument whose rotator holds the telescope's pupil fixed on its detector (as angular
differential imaging needs: the pupil-fixed aberrations and their speckles stay put) sees the sky
turn by the target's parallactic angle q, the angle at the target from the direction of the
celestial pole to that of the zenith, positive through east (Meeus, *Astronomical Algorithms*,
2nd ed., 1998, eq. 14.1):

    tan q = sin H / (tan(phi) cos(delta) - sin(delta) cos H),

with H the hour angle, delta the declination (both of date) and phi the site's latitude. q is 0
at the upper transit of a star south of the zenith (180 deg north of it) and turns fastest there,
at dq/dH = cos(phi) / (cos(delta) sin(phi - delta)).

The epochs of an observation are its frames' mid-exposure times: the hour angles asked for,
measured from the target's upper transit nearest the night asked for, turned into times at the
sidereal rate, and each frame's hour angle and declination of date computed back by astropy
(apparent place, `astropy.coordinates.TETE`, and the local apparent sidereal time).
"""

from __future__ import annotations

from dataclasses import dataclass

import astropy.units as u
import numpy as np
from astropy.coordinates import TETE, EarthLocation, SkyCoord
from astropy.time import Time
from astropy.utils import iers

from psidesign.errors import DesignError

#: Sidereal days per solar day (the rate of the hour angle, per unit of UT1; IERS Conventions).
SIDEREAL_RATE = 1.002737909350795


def parallactic_angle(hour_angle, declination, latitude) -> u.Quantity:
    """The parallactic angle [deg] (Meeus eq. 14.1) of hour angles, declinations of date and a
    latitude (astropy angles, broadcast), in (-180, 180]."""
    h, d, p = (
        np.asarray(u.Quantity(a).to_value(u.rad)) for a in (hour_angle, declination, latitude)
    )
    return np.degrees(np.arctan2(np.sin(h), np.tan(p) * np.cos(d) - np.sin(d) * np.cos(h))) * u.deg


def _apparent(target: SkyCoord, location: EarthLocation, times: Time):
    """Hour angle and declination of date [rad] of ``target`` at ``times`` (IERS tables as
    installed: no download, so a machine off the internet gets the same numbers)."""
    with iers.conf.set_temp("auto_download", False), iers.conf.set_temp("auto_max_age", None):
        apparent = target.transform_to(TETE(obstime=times, location=location))
        sidereal = times.sidereal_time("apparent", longitude=location.lon)
    hour_angle = (sidereal - apparent.ra).wrap_at(180 * u.deg)
    return hour_angle, apparent.dec


def upper_transit(target: SkyCoord, location: EarthLocation, near: Time) -> Time:
    """The target's upper transit nearest ``near`` (hour angle 0, to a millisecond)."""
    time = near
    for _ in range(4):  # the hour angle's rate is constant to 1e-8: converged after two
        hour_angle, _ = _apparent(target, location, time)
        time = time - (hour_angle.to_value(u.hourangle) / SIDEREAL_RATE) * u.hour
    return time


@dataclass(frozen=True)
class Epochs:
    """The frames of an observation: mid-exposure times, hour angles and parallactic angles."""

    times: Time
    hour_angle: u.Quantity
    declination: u.Quantity
    parallactic_angle: u.Quantity

    @property
    def rotation(self) -> u.Quantity:
        """The field's rotation over the observation [deg]: the last angle less the first."""
        angles = np.unwrap(self.parallactic_angle.to_value(u.rad))
        return np.degrees(angles[-1] - angles[0]) * u.deg


def observation_epochs(
    target: SkyCoord, location: EarthLocation, night: Time, hour_angles: u.Quantity
) -> Epochs:
    """The epochs of frames at ``hour_angles`` (from the upper transit nearest ``night``; an
    hour angle is refused beyond 12 h either side)."""
    hour_angles = u.Quantity(hour_angles, u.hourangle)
    if hour_angles.ndim != 1 or not len(hour_angles):
        raise DesignError("an observation needs at least one frame")
    if np.any(np.abs(hour_angles.to_value(u.hourangle)) > 12):
        raise DesignError(
            f"hour angles {hour_angles.min():.2f} to {hour_angles.max():.2f}: expected -12 to +12 h"
        )
    transit = upper_transit(target, location, night)
    times = transit + (hour_angles.to_value(u.hourangle) / SIDEREAL_RATE) * u.hour
    hour_angle, declination = _apparent(target, location, times)
    angles = parallactic_angle(hour_angle, declination, location.lat)
    return Epochs(times, hour_angle.to(u.hourangle), declination.to(u.deg), angles)
