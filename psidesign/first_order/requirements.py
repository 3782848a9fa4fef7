"""Requirement checks of the first-order design against the definition's ``[requirements]``.

The PSI-Red requirements are those listed at the start of paper section 2. Five can be computed:
use over a broad wavelength range (ideally 0.5-14 um: every warm surface's coating usable over
it, as two checks), the minimum number of warm surfaces before the science instrument (fewer
than MIRAO's), a field of view of at least 10 arcsec for the science instruments and the WFS,
0.25 m projected actuator spacing, and WFS sampling about 30% oversampled compared to the
actuators. The sixth, dichroic-based division of light, is a design note
(``light_division``).
"""

from __future__ import annotations

from dataclasses import dataclass

import astropy.units as u

from psidesign.definitions.system import System
from psidesign.first_order.relay import DMDesign, RelayDesign
from psidesign.first_order.wfs import WFSDesign

# Comparisons allow for floating-point round-off, not for engineering margin: 30 m / 120 must meet
# a 0.25 m requirement.
_RELATIVE_ROUNDOFF = 1e-9


@dataclass(frozen=True)
class RequirementCheck:
    """One requirement: what is required, what the design achieves, and whether that passes.

    Attributes
    ----------
    name : str
    required : str
        The requirement as a readable condition, such as ``<= 0.25 m``.
    achieved : float or None
        The achieved value, in ``unit`` (None when it cannot be known).
    unit : str
    passed : bool
    """

    name: str
    required: str
    achieved: float | None
    unit: str
    passed: bool


def _bound(name: str, achieved: u.Quantity, limit: u.Quantity, *, upper: bool):
    """A check that ``achieved`` is at most (``upper``) or at least ``limit``."""
    value = float(achieved.to_value(limit.unit))
    if upper:
        passed = value <= limit.value * (1 + _RELATIVE_ROUNDOFF)
    else:
        passed = value >= limit.value * (1 - _RELATIVE_ROUNDOFF)
    comparator = "<=" if upper else ">="
    required = f"{comparator} {limit.value:g} {limit.unit}"
    return RequirementCheck(name, required, value, str(limit.unit), bool(passed))


def check_requirements(
    system: System,
    dm: DMDesign | None,
    relay: RelayDesign | None,
    wfs: WFSDesign | None,
    compared: System | None = None,
) -> list[RequirementCheck]:
    """Check every requirement the definition states against the first-order design.

    ``compared`` is the system named by ``fewer_warm_surfaces_than``. A requirement on a part the
    definition lacks (a field of view without a relay, a sampling without a WFS, a wavelength
    range without surfaces) is skipped rather than guessed.
    """
    requirements = system.requirements
    checks = []
    unstated = [s.name for s in system.surfaces if s.usable_from is None or s.usable_to is None]
    for limit, bound, side, pick, upper in (
        (requirements.usable_from, "usable_from", "shortest", max, True),
        (requirements.usable_to, "usable_to", "longest", min, False),
    ):
        if limit is None or not system.surfaces:
            continue
        name = f"{side} wavelength all warm coatings serve"
        if unstated:  # a surface of unknown range cannot be said to meet it
            comparator = "<=" if upper else ">="
            checks.append(
                RequirementCheck(
                    name,
                    f"{comparator} {limit.to(u.um):g} ({unstated[0]} states no usable range)",
                    None,
                    "um",
                    False,
                )
            )
            continue
        achieved = pick(getattr(s, bound) for s in system.surfaces)
        checks.append(_bound(name, achieved, limit.to(u.um), upper=upper))
    if compared is not None:
        limit = len(compared.surfaces)
        count = len(system.surfaces)
        checks.append(
            RequirementCheck(
                "warm surfaces before the science instrument",
                f"< {limit} ({compared.name}'s)",
                count,
                "surfaces",
                count < limit,
            )
        )
    if requirements.projected_actuator_pitch_max is not None and dm is not None:
        checks.append(
            _bound(
                "projected actuator pitch on M1",
                dm.projected_actuator_pitch,
                requirements.projected_actuator_pitch_max.to(u.m),
                upper=True,
            )
        )
    if requirements.fov_min is not None and relay is not None:
        # What the relay optic passes unvignetted, or the design field when its size is not given.
        achieved = relay.unvignetted_fov if relay.unvignetted_fov is not None else relay.fov
        checks.append(
            _bound(
                "unvignetted field of view",
                achieved,
                requirements.fov_min.to(u.arcsec),
                upper=False,
            )
        )
    if requirements.wfs_oversampling is not None and wfs is not None and wfs.oversampling:
        target = requirements.wfs_oversampling
        tolerance = requirements.wfs_oversampling_tolerance or 0.0
        checks.append(
            RequirementCheck(
                "WFS pixels per actuator across the pupil",
                f"{target:g} +/- {tolerance:g}",
                wfs.oversampling,
                "px/actuator",
                abs(wfs.oversampling - target) <= tolerance * (1 + _RELATIVE_ROUNDOFF),
            )
        )
    return checks
