"""First-order AO error budget of a system, from the same definition the simulator uses.

Terms, each a wavefront error in nm (independent of wavelength, since r0 scales as lambda^(6/5)):

- **fitting**: the least-squares fit of the system's own DM, its Gaussian influence functions at
  ``[dm] coupling``, to von Karman turbulence (`psidesign.budget.dm_fitting`; PSI-Red's
  kappa = 0.284 in kappa (d / r0)^(5/3), d = D / N the projected actuator pitch), or a
  ``[budget] fitting_coefficient`` kappa when the definition gives one; Hudgin's 0.28 (1977,
  JOSA 67, 393) and the ideal mirror that corrects the square band exactly (the von Karman
  spectrum outside it, `turbulence.square_band_residual_variance`, kappa = 0.231 for
  Kolmogorov), the lower bound, are stated beside it. A modal reconstructor keeping a share c of
  the DM's modes controls the band of pitch d / sqrt(c): the turbulence between the two bands is
  added.
- **servo-lag**: the turbulence inside the DM's band through the integrator's rejection,
  W(f) |E(f . v)|^2 under frozen flow, integrated (`psidesign.budget.residual_psd.servo_psd`): the
  corrected band only reaches temporal frequencies v / (2 d), far below the loop's bandwidth, so
  the error grows as v / F. Greenwood's (f_G / f_3dB)^(5/3) (Greenwood 1977, JOSA 67, 390; Hardy
  1998 section 9.5), f_G = 0.427 v / r0, which counts the spatial frequencies beyond the DM's
  cut-off that the fitting term holds, is stated beside it (f_3dB from
  `psidesign.budget.control_loop`). With ``[loop] controller = "predictive"`` the servo-lag,
  aliasing and noise terms are those of its local linear predictor, its long-telemetry limit
  under frozen flow (`psidesign.budget.prediction`).
- **aliasing** and **photon noise**: the integrals over the controlled band of the Fourier model
  of `psidesign.budget.residual_psd`. Aliasing is the pyramid's (its sensitivity below) of what
  lies beyond the reconstructor's sampling, the DM's pitch for a zonal one. The noise of a
  modulated pyramid is that of a slope sensor
  at low spatial frequencies: its geometric response to a tilt theta is (2/pi) arcsin(theta /
  alpha) for a modulation radius alpha (Ragazzoni 1996, J. Mod. Opt. 43, 289; Verinaud 2004, Opt.
  Commun. 233, 27), so the gradient noise per sub-aperture is sigma_g = (2 pi / lambda) (pi alpha
  / 2) / sqrt(N_sub) = pi^2 m / (D sqrt(N_sub)) for alpha = m lambda / D; above
  f_s = (pi / 2) m / D its phase sensitivity has reached 1 and stays there (the slope sensor's
  model would be optimistic there).
- **segment piston** and **power-law phase screen**: static errors, what remains after the DM's
  best fit (`psidesign.budget.static_aberrations`: the part of their spectrum outside the DM's
  band, since an integrator removes a static error inside it, and what the pyramid aliases into
  it). Segment pistons are given as a surface RMS on the primary, the wavefront error is twice
  that (the paper's Keck tuning is 120 nm on the primary); of Keck II's 240 nm the DM leaves
  106 nm (85.0 nm outside its band on the pupil's ``[telescope] segment_size`` hexagons, 27.6 nm
  aliased into it, and 56.6 nm of the pistons' own tip/tilt, which a DM kept free of tip/tilt
  leaves without a tip/tilt loop).
- further **static** terms as numbers; **tip/tilt** is excluded when the turbulence has it removed,
  as in the paper; kept, its upper bound, the von Karman Z-tilt of both axes
  (`psidesign.budget.turbulence.tilt_variance`): there is no tip/tilt loop, and the DM loop,
  which removes the slopes' means, keeps its commands free of tip/tilt in the simulation (issue
  29: a DM that made it let it wander unseen), so that the turbulence's tip/tilt stays whole.

The total is the quadrature sum, the Strehl ratio exp(-(2 pi sigma / lambda)^2) (extended
Marechal approximation), and the total on the primary is half the wavefront error.

The expected raw coronagraphic contrast at a separation s (in lambda/D) is the residual spectrum at
f = s / D over the pupil area, W(f) / (pi D^2 / 4) in units of the stellar peak, for an ideal
coronagraph that removes the coherent core (the halo of a small residual phase).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import astropy.units as u
import numpy as np

from psidesign.budget import (
    control_loop,
    dm_fitting,
    petal_modes,
    prediction,
    residual_psd,
    static_aberrations,
    tip_tilt_sensing,
    turbulence,
    vibrations,
)
from psidesign.definitions.scenario import Scenario
from psidesign.definitions.system import Predictor, System
from psidesign.errors import DesignError
from psidesign.thermal.background import effective_wfs_photons

#: The name of the WFS's photon-noise term.
NOISE_TERM = "WFS photon noise"

#: The terms psisim's breakdown measures (`psisim.studies.breakdown`), with the budget's names;
#: the breakdown's "other" is the budget's remaining terms (static aberrations, tip/tilt).
BREAKDOWN_TERMS = {
    "fitting": "DM fitting",
    "servo_lag": "servo-lag",
    "aliasing": "WFS aliasing",
    "noise": NOISE_TERM,
}


@dataclass(frozen=True)
class Term:
    """One error term: its wavefront error, the formula with its inputs, and its source."""

    name: str
    wfe_nm: float
    formula: str


@dataclass(frozen=True)
class ErrorBudget:
    """The error budget of one system in one scenario.

    Attributes
    ----------
    terms : list of Term
    total_wfe_nm : float
        Quadrature sum of the terms.
    strehl : dict of float to float
        Strehl ratio (extended Marechal) at each wavelength in micrometres.
    r0_500nm_m : float
    separation_lambda_d, contrast : ndarray
        The analytic raw coronagraphic contrast curve.
    petal : Term or None
        The residual's part in the petal modes (`psidesign.budget.petal_modes`), a share of the
        terms, not one of them; None without ``[telescope] pupil_fragments``.
    """

    system: System
    scenario: Scenario
    magnitude: float
    terms: list[Term]
    total_wfe_nm: float
    strehl: dict[float, float]
    r0_500nm_m: float
    photons_per_subaperture: float
    separation_lambda_d: np.ndarray
    contrast: np.ndarray
    petal: Term | None = None

    @property
    def too_faint(self) -> str | None:
        """Why the guide star is too faint for the loop to close, or None. The budget's terms
        are linear: the pyramid's response to the residual and the noise's propagation through
        the loop hold while the phase the WFS sees is well under a radian. Once the photon noise
        alone is a radian at the WFS wavelength the sensor's signal is lost in it (fewer than
        about 0.1 photon a sub-aperture and frame for PSI-Red at 1 kHz) and its terms mean
        nothing."""
        wfs = self.system.wfs
        limit_nm = wfs.wavelength.to_value(u.nm) / (2 * math.pi)
        noise = next(term.wfe_nm for term in self.terms if term.name == NOISE_TERM)
        if noise <= limit_nm:
            return None
        return (
            f"{wfs.band} = {self.magnitude:g} is too faint to close {self.system.name}'s loop at "
            f"{self.system.loop.frame_rate.to_value(u.Hz):g} Hz: "
            f"{self.photons_per_subaperture:.3g} photons per sub-aperture and frame leave "
            f"{noise:.0f} nm of photon noise, over a radian at the "
            f"{wfs.wavelength.to_value(u.um):g} um WFS wavelength ({limit_nm:.0f} nm), where the "
            "budget's linear terms no longer hold"
        )

    def require_closed_loop(self) -> ErrorBudget:
        """This budget, refused in one line (`DesignError`) when its star is `too_faint`."""
        if self.too_faint is not None:
            raise DesignError(self.too_faint)
        return self

    @property
    def total_on_primary_nm(self) -> float:
        """The total as a surface on the primary [nm]: half the wavefront."""
        return self.total_wfe_nm / 2


def _need(system: System, *parts: str) -> None:
    missing = [part for part in parts if getattr(system, part) is None]
    if missing:
        raise DesignError(
            f"{system.source}: an error budget needs " + ", ".join(f"[{part}]" for part in missing)
        )
    for key in ("modulation_radius_lambda_d", "throughput"):
        if getattr(system.wfs, key) is None:
            raise DesignError(f"{system.source}: an error budget needs [wfs] {key}")


def marechal_strehl(wfe_nm: float, wavelength_nm: float) -> float:
    """The extended Marechal approximation, exp(-(2 pi sigma / lambda)^2)."""
    return math.exp(-((2 * math.pi * wfe_nm / wavelength_nm) ** 2))


def _nm(variance_rad2_500: float) -> float:
    """RMS wavefront error in nm from a phase variance in rad^2 at 500 nm."""
    return math.sqrt(variance_rad2_500) * 500.0 / (2 * math.pi)


def _tilt_mas(variance_per_axis: float, diameter: float) -> float:
    """A Z-tilt's phase variance per axis [rad^2 at 500 nm] as an angle on the sky [mas]: the
    plane 2 a x / R of RMS a tilts by 4 a / D radians of phase per metre."""
    angle = math.sqrt(variance_per_axis) * 4 / diameter * 500e-9 / (2 * math.pi)
    return angle * u.rad.to(u.mas)


def _tip_tilt_terms(system, scenario, diameter, r0, layers, frame_rate, wfs_photons) -> list:
    """The tip/tilt terms: the turbulence's tip/tilt (excluded when the scenario removes it, as
    the paper does), the vibrations when it has any, and with a ``[tip_tilt]`` loop its noise;
    each through the loop's rejection (and noise transfer), or without a loop its upper bound,
    the whole disturbance (the DM loop, which removes the slopes' means, corrects it only in
    part)."""
    atmosphere, loop = scenario.atmosphere, system.tip_tilt
    vibrating = bool(scenario.vibrations) or scenario.vibration_spectrum is not None
    unbounded = (
        "no tip/tilt loop, and the DM loop, which removes the slopes' means, corrects it only "
        "in part (not modelled here; not in the contrast curve)"
    )
    rejection = None
    if loop is not None:
        rate = loop.frame_rate(system.loop.frame_rate).to_value(u.Hz)
        control_loop.check_stable(
            rate, loop.gain, loop.delay_frames, f"{system.source}: [tip_tilt]"
        )
        described = f"integrator, g = {loop.gain:g}, {loop.delay_frames} frame delay, {rate:g} Hz"

        def rejection(f):
            return control_loop.rejection(f, rate, loop.gain, loop.delay_frames)

    terms = []
    if atmosphere.tip_tilt_removed:
        terms.append(
            Term(
                "tip/tilt",
                0.0,
                "excluded: tip and tilt are removed from the turbulence, as in the paper",
            )
        )
    else:
        outer_scale = atmosphere.outer_scale.to_value(u.m)
        per_axis = turbulence.tilt_variance(diameter, r0, outer_scale)  # rad^2 at 500 nm
        source = f"Noll's Z-tilt of von Karman turbulence, L0 = {outer_scale:g} m"
        if loop is None:
            terms.append(
                Term(
                    "tip/tilt",
                    _nm(2 * per_axis),
                    f"upper bound, the turbulence's tip/tilt: {_tilt_mas(per_axis, diameter):.0f} "
                    f"mas RMS per axis on the sky ({source}); {unbounded}",
                )
            )
        else:
            left = turbulence.tilt_residual_variance(diameter, r0, outer_scale, layers, rejection)
            terms.append(
                Term(
                    "tip/tilt",
                    _nm(left),
                    f"the turbulence's {_tilt_mas(per_axis, diameter):.0f} mas RMS per axis "
                    f"({source}) through the tip/tilt loop's rejection ({described}, frozen "
                    f"flow): {_tilt_mas(left / 2, diameter):.2f} mas per axis left; not in the "
                    "contrast curve",
                )
            )
    if vibrating:
        terms.append(_vibration_term(scenario, diameter, frame_rate, loop, rejection, unbounded))
    if loop is not None:
        terms.append(_tip_tilt_noise_term(system, scenario, diameter, rate, wfs_photons, described))
    return terms


def _vibration_term(scenario, diameter, frame_rate, loop, rejection, unbounded) -> Term:
    """The vibrations' image motion, through the tip/tilt loop's rejection or, without a loop, all
    of it (`psidesign.budget.vibrations`)."""
    nyquist = frame_rate / 2
    if rejection is None:
        rejection = np.ones_like  # no loop rejects nothing
    variance = 0.0  # rad^2 on the sky, both axes
    described = []
    for line in scenario.vibrations:
        rms = line.rms.to_value(u.rad)
        f0 = line.frequency.to_value(u.Hz)
        variance += vibrations.residual_variance(rms, f0, line.damping, nyquist, rejection)
        described.append(f"{line.rms.to(u.mas):.3g} at {line.frequency:g}")
    spectrum = scenario.vibration_spectrum
    if spectrum is not None:
        f = spectrum.frequency.to_value(u.Hz)
        for psd in (spectrum.tip, spectrum.tilt):
            variance += vibrations.spectrum_residual_variance(
                f, psd.to_value(u.rad**2 / u.Hz), rejection
            )
        tip, tilt = spectrum.rms()
        described.append(f"the measured PSD {spectrum.path} ({tip:.3g} tip, {tilt:.3g} tilt)")
    left = math.sqrt(variance) * u.rad.to(u.mas)
    what = ", ".join(described)
    if loop is None:
        formula = f"upper bound, all of the vibrations: {what}; {unbounded}"
    else:
        formula = (
            f"{what}, through the tip/tilt loop's rejection |E(f)|^2: {left:.2f} mas RMS on the "
            "sky left; not in the contrast curve"
        )
    return Term(
        "vibrations", tip_tilt_sensing.tilt_wavefront_nm(math.sqrt(variance), diameter), formula
    )


def _tip_tilt_noise_term(system, scenario, diameter, rate, wfs_photons, described) -> Term:
    """The photon noise of the tip/tilt loop's measurement (`psidesign.budget.tip_tilt_sensing`)
    through its noise gain, both axes."""
    loop = system.tip_tilt
    gain = control_loop.noise_gain(rate, loop.gain, loop.delay_frames)
    if loop.sensor == "pyramid":
        modulation = system.wfs.modulation_radius_lambda_d
        wavelength = system.wfs.wavelength.to_value(u.m)
        angle = tip_tilt_sensing.pyramid_tilt_noise(modulation, wavelength, wfs_photons, diameter)
        how = (
            f"the pyramid's mean slopes: (pi/2) m lambda / (D sqrt(N)) per axis, m = "
            f"{modulation:g} lambda/D, N = {wfs_photons:.4g} photons a frame"
        )
    else:
        photons = tip_tilt_sensing.separate_sensor_photons(
            loop, scenario.guide_star.magnitude, diameter, system.loop.frame_rate
        )
        angle = tip_tilt_sensing.centroid_noise(loop.wavelength.to_value(u.m), photons, diameter)
        how = (
            f"a diffraction-limited centroid at {loop.wavelength:g}: lambda / (2 sqrt(2N) D) per "
            f"axis, N = {photons:.4g} photons a frame ({loop.band}, throughput {loop.throughput:g};"
            " the guide star's magnitude taken in that band)"
        )
    variance = 2 * angle**2 * gain  # rad^2 on the sky, both axes, on the tip/tilt mirror
    return Term(
        "tip/tilt noise",
        tip_tilt_sensing.tilt_wavefront_nm(math.sqrt(variance), diameter),
        f"{how}, x noise gain {gain:.3f} ({described}): "
        f"{math.sqrt(variance / 2) * u.rad.to(u.mas):.3f} mas per axis",
    )


def _fitting_term(system, model, r0, ideal_nm, controlled_share) -> Term:
    """The DM's fitting error: given as a coefficient, or the least-squares fit of its own
    influence functions (`psidesign.budget.dm_fitting`), with a modal reconstructor's
    uncontrolled modes (the turbulence between its band and the DM's) added."""
    pitch, kappa = model.mirror_pitch, system.budget.fitting_coefficient
    scale = (pitch / r0) ** (5 / 3)
    if kappa is not None:
        return Term(
            "DM fitting",
            _nm(kappa * scale),
            f"kappa (d/r0)^(5/3) at 500 nm, kappa = {kappa:g} as the definition gives it, "
            f"d = D/N = {pitch:.3f} m, r0 = {r0:.3f} m; Hudgin's 0.28 for Gaussian influence "
            f"functions gives {_nm(0.28 * scale):.1f} nm and an ideal mirror correcting the square "
            f"band exactly {ideal_nm:.1f} nm, the lower bound",
        )
    variance = dm_fitting.residual_variance(
        pitch, model.coupling, r0, model.outer_scale, model.diameter
    )
    described = (
        f"the least-squares fit of the DM's own Gaussian influence functions (coupling "
        f"{model.coupling:g} at the nearest actuator) to von Karman turbulence (L0 = "
        f"{model.outer_scale:g} m), an infinite mirror in the Fourier domain: kappa = "
        f"{variance / scale:.3f} in kappa (d/r0)^(5/3) at 500 nm, d = D/N = {pitch:.3f} m, "
        f"r0 = {r0:.3f} m; Hudgin's kappa = 0.28 gives {_nm(0.28 * scale):.1f} nm and an ideal "
        f"mirror correcting the square band exactly {ideal_nm:.1f} nm, the lower bound. Its "
        "limit: the pupil's edges, gaps and spiders are not counted (psisim's fit leaves 14% "
        "more on the TMT pupil, 4% less on Keck II's)"
    )
    if controlled_share < 1:
        between = turbulence.square_band_residual_variance(
            r0, model.outer_scale, model.cutoff
        ) - turbulence.square_band_residual_variance(r0, model.outer_scale, 1 / (2 * pitch))
        variance += between
        described += (
            f"; with the {_nm(between):.1f} nm of the turbulence between the DM's band and the "
            f"modal reconstructor's ({controlled_share:g} of the modes, as a square band of "
            f"pitch d/sqrt({controlled_share:g}))"
        )
    return Term("DM fitting", _nm(variance), described)


def compute_budget(
    system: System, scenario: Scenario, magnitude: float | None = None
) -> ErrorBudget:
    """The error budget of a system in a scenario (or with another guide-star magnitude).

    Raises
    ------
    DesignError
        When the definition lacks a part the budget needs, or the loop is unstable.
    """
    _need(system, "dm", "wfs", "loop", "science")
    telescope, dm, wfs, loop = system.telescope, system.dm, system.wfs, system.loop
    atmosphere = scenario.atmosphere
    magnitude = scenario.guide_star.magnitude if magnitude is None else float(magnitude)
    diameter = telescope.diameter.to_value(u.m)
    pitch = diameter / dm.actuators_across
    wfs_pitch = diameter / wfs.pupil_px
    control = system.control
    controlled_share = control.modal_cutoff if control.basis == "modal" else 1.0
    controlled_pitch = pitch / math.sqrt(controlled_share)
    frame_rate = loop.frame_rate.to_value(u.Hz)
    control_loop.check_stable(frame_rate, loop.gain, loop.delay_frames, f"{system.source}: [loop]")
    r0 = turbulence.fried_parameter(atmosphere.seeing).to_value(u.m)
    wind = atmosphere.equivalent_wind_speed.to_value(u.m / u.s)
    layers = atmosphere.wind_velocities
    area = math.pi / 4 * diameter**2
    photons = system.wfs_photons_per_frame(magnitude)
    photons_per_subaperture = effective_wfs_photons(system, scenario, photons * wfs_pitch**2 / area)
    modulation = wfs.modulation_radius_lambda_d
    slope_noise = math.pi**2 * modulation / (diameter * math.sqrt(photons_per_subaperture))
    budget = system.budget
    piston_nm = 2 * scenario.aberrations.segment_piston_rms_on_primary.to_value(u.nm)
    segment_area = telescope.segment_area
    segment_size = None if telescope.segment_size is None else telescope.segment_size.to_value(u.m)
    model = residual_psd.AOModel(
        diameter=diameter,
        actuator_pitch=controlled_pitch,
        wfs_pitch=wfs_pitch,
        r0=r0,
        outer_scale=atmosphere.outer_scale.to_value(u.m),
        layers=layers,
        frame_rate=frame_rate,
        gain=loop.gain,
        delay_frames=loop.delay_frames,
        slope_noise=slope_noise,
        wfs_wavelength=wfs.wavelength.to_value(u.m),
        modulation_radius_lambda_d=modulation,
        segment_piston=piston_nm,
        segment_area=segment_area,
        segment_size=segment_size,
        dm_pitch=pitch,
        coupling=dm.coupling,
    )
    grid = residual_psd.make_grid(model)

    greenwood = turbulence.greenwood_frequency(r0 * u.m, wind * u.m / u.s).to_value(u.Hz)
    bandwidth = control_loop.rejection_bandwidth(frame_rate, loop.gain, loop.delay_frames)
    noise_gain = control_loop.noise_gain(frame_rate, loop.gain, loop.delay_frames)
    servo = residual_psd.servo_psd(grid, model)
    integrator_servo_nm = math.sqrt(grid.integrate(servo))
    predictive = loop.controller == "predictive"
    if predictive:
        predictor = _predictor_model(loop)
        spectra = prediction.spectra(grid, model, predictor)
        servo, aliasing, noise = spectra.servo_lag, spectra.aliasing, spectra.noise
    else:
        aliasing = residual_psd.aliasing_psd(grid, model)
        noise = residual_psd.noise_psd(grid, model)
    ideal_fitting = _nm(
        turbulence.square_band_residual_variance(r0, model.outer_scale, 1 / (2 * pitch))
    )
    greenwood_nm = _nm((greenwood / bandwidth) ** (5 / 3))
    corrected_band = model.cutoff * max(math.hypot(vx, vy) for _, vx, vy in layers)
    if predictive:
        servo_formula = (
            "the error of the predictive controller's local linear predictor under frozen "
            f"flow, learned on the turbulence alone ({predictor.describe()}; "
            f"psidesign.budget.prediction), {loop.delay_frames} frame(s) ahead at "
            f"{frame_rate:g} Hz; the integrator at g = {loop.gain:g} would leave "
            f"{integrator_servo_nm:.1f} nm"
        )
    else:
        servo_formula = (
            f"the turbulence inside the DM's band through the loop's rejection |E(f.v)|^2 "
            f"(frozen flow: temporal frequencies up to v/(2d) = {corrected_band:.1f} Hz; "
            f"integrator, g = {loop.gain:g}, {loop.delay_frames} frame delay, {frame_rate:g} Hz, "
            f"f_3dB = {bandwidth:.1f} Hz); Greenwood's (f_G/f_3dB)^(5/3) with f_G = 0.427 v/r0 "
            f"= {greenwood:.1f} Hz would say {greenwood_nm:.1f} nm, counting the frequencies "
            "beyond the DM's cut-off that the fitting term holds"
        )
    terms = [
        _fitting_term(system, model, r0, ideal_fitting, controlled_share),
        Term(
            "servo-lag",
            _root_of(grid.integrate(servo)),
            servo_formula,
        ),
        Term(
            "WFS aliasing",
            _root_of(grid.integrate(aliasing)),
            "the pyramid's aliasing of the spectrum beyond the reconstructor's sampling "
            f"d_r = {controlled_pitch:.3f} m into the band it controls, (s(f_k)/s(f))^2 with its "
            "sensitivity s a slope sensor's below f_s and 1 above, "
            + (
                "read by the predictor: what learning with it adds to the predictor's error "
                "and what of it the predictor passes into the commands"
                if predictive
                else "through the loop's noise transfer"
            )
            + f" (von Karman L0 = {model.outer_scale:g} m): the {control.basis} "
            "reconstructor returns one command per "
            + ("actuator" if controlled_share == 1 else f"mode, {controlled_share:g} of the DM's")
            + f", so the pyramid's finer sampling (d_s = D/{wfs.pupil_px} = {wfs_pitch:.3f} m) "
            "reads what lies between that band and its own Nyquist into it; TIPTOP's pyramid "
            "model, sub-apertures of the DM's pitch. Its limit: the pyramid's pixels, finer "
            "than the DM's pitch, average less than a sub-aperture of that pitch would "
            "(psisim's breakdown: 0.70x for PSI-Red's 1.3x finer pixels; 1.16x for Keck II)",
        ),
        Term(
            NOISE_TERM,
            _root_of(grid.integrate(noise)),
            "sigma_g^2 d_s^2 / (4 pi^2 min(f, f_s)^2) over the controlled band "
            + (
                "read by the predictor, white in time: what learning with it adds to the "
                "predictor's error and what of it the predictor passes into the commands "
                f"(the integrator's noise gain would be {noise_gain:.3f})"
                if predictive
                else f"x noise gain {noise_gain:.3f}"
            )
            + ", the pyramid's response saturating above f_s = (pi/2) m/D = "
            f"{residual_psd.saturation_frequency(model):.3f} /m; "
            f"sigma_g = pi^2 m / (D sqrt(N_sub)), m = {modulation:g} lambda/D, "
            f"N_sub = {photons_per_subaperture:.4g} photons per sub-aperture and frame "
            f"({wfs.band} = {magnitude:g}, throughput {wfs.throughput:g}"
            + (
                "; the detector's noise and background as photons that give the same noise)"
                if scenario.detector_noise
                else ")"
            )
            + ". Its limit: a modulated pyramid's sensitivity above f_s is below the unit one "
            "assumed (psisim's breakdown measures 1.6x this noise for PSI-Red, 1.8x for Keck II)",
        ),
    ]
    if piston_nm > 0 and segment_area == 0:
        raise DesignError(
            f"{system.source}: segment pistons of {piston_nm / 2:g} nm need [telescope] segments"
        )
    piston = residual_psd.piston_psd(grid, model)
    piston_aliased = grid.integrate(np.where(residual_psd.controlled(grid, model), piston, 0.0))
    piston_fit = static_aberrations.segment_piston_residual(
        piston_nm, segment_area, pitch, segment_size
    )
    # The DM's commands kept free of tip/tilt and no tip/tilt loop: the pistons' own tip/tilt,
    # sigma sqrt(2 / N) for N random pistons tiling the pupil, is left.
    left_tilted = system.tip_tilt is None and control.dm_tip_tilt_filtered and piston_nm > 0
    piston_tilt = piston_nm * math.sqrt(2 / telescope.segments) if left_tilted else 0.0
    terms.append(
        Term(
            "segment piston (static)",
            math.sqrt(piston_fit**2 + piston_aliased + piston_tilt**2),
            f"{piston_nm:g} nm = 2 x {piston_nm / 2:g} nm RMS on the primary, after the DM's "
            f"best fit: {piston_fit:.1f} nm outside the DM's band (an ideal mirror of the band; "
            + (
                f"hexagonal segments {segment_size:g} m corner to corner"
                if segment_size is not None
                else "segments as squares of their area"
            )
            + f", {segment_area:.3g} m^2, d = {pitch:.3f} m), "
            f"{math.sqrt(piston_aliased):.1f} nm the pyramid aliases into it, as it does the "
            "turbulence, and "
            + (
                f"their own tip/tilt, sigma sqrt(2 / N) = {piston_tilt:.1f} nm for N = "
                f"{telescope.segments} (the DM's commands are kept free of tip/tilt and there "
                "is no tip/tilt loop: a single draw of pistons has its own, the runs' "
                "telemetry 41 nm for Keck II's, 7.5 nm for PSI-Red's)"
                if left_tilted
                else "no tip/tilt of theirs (the loop removes it)"
            )
            if piston_nm > 0
            else "none in this scenario",
        )
    )
    aberrations = scenario.aberrations
    peak_to_valley = aberrations.phase_peak_to_valley.to_value(u.nm)
    if peak_to_valley > 0:
        pupil_px = wfs.pupil_px * system.simulation.optics_oversampling
        rms, left = static_aberrations.power_law_residual(
            peak_to_valley, aberrations.phase_psd_exponent, pupil_px, dm.actuators_across
        )
        terms.append(
            Term(
                "power-law phase screen (static)",
                left,
                f"{peak_to_valley:g} nm peak-to-valley, PSD ~ f^{aberrations.phase_psd_exponent:g}"
                f" ({rms:.1f} nm RMS) after the DM's best fit: the part outside the DM's band, "
                f"mean of {static_aberrations.SCREEN_DRAWS} draws on {pupil_px} px",
            )
        )
    for name, value in (budget.static or {}).items():
        terms.append(Term(name, value.to_value(u.nm), "static term given in the definition"))
    scenario.check_vibrations(loop.frame_rate, f"{system.source} [loop]")
    terms += _tip_tilt_terms(system, scenario, diameter, r0, layers, frame_rate, photons)
    total = math.sqrt(sum(term.wfe_nm**2 for term in terms))
    wavelengths = budget.strehl_wavelengths or (wfs.wavelength, system.science.wavelength)
    strehl = {
        round(float(w.to_value(u.um)), 6): marechal_strehl(total, w.to_value(u.nm))
        for w in wavelengths
    }

    residual = residual_psd.fitting_psd(grid, model) + servo + aliasing + noise + piston
    petal = _petal_share(telescope, grid, model, residual)
    separations = np.arange(1.0, math.floor(0.75 * dm.actuators_across) + 1)
    science_nm = system.science.wavelength.to_value(u.nm)
    spectrum = residual_psd.azimuthal_mean(grid, residual, separations / diameter)
    contrast = spectrum * (2 * math.pi / science_nm) ** 2 / area
    return ErrorBudget(
        system=system,
        scenario=scenario,
        magnitude=magnitude,
        terms=terms,
        total_wfe_nm=total,
        strehl=strehl,
        r0_500nm_m=r0,
        photons_per_subaperture=photons_per_subaperture,
        separation_lambda_d=separations,
        contrast=contrast,
        petal=petal,
    )


def recorded_budget(definition: dict) -> ErrorBudget:
    """The budget of a configuration recorded as ``{"system": name or path, "scenario": name,
    path or None, "set": ["KEY=VALUE", ...]}`` (what an observing sequence and each point of a
    trade record, `psisim.observing.observation.Observation.definition`). A record without
    those keys raises KeyError or TypeError; a definition that cannot be resolved,
    DesignError."""
    from psidesign.definitions.documents import split_overrides
    from psidesign.definitions.scenario import scenario_for
    from psidesign.definitions.system import load_system

    system_overrides, scenario_overrides = split_overrides(definition["set"])
    system = load_system(definition["system"], system_overrides)
    return compute_budget(
        system, scenario_for(system, definition.get("scenario"), scenario_overrides)
    )


def _predictor_model(loop) -> prediction.LocalPredictorModel:
    """The budget's model of a ``[loop.predictor]`` (its defaults when absent)."""
    predictor = loop.predictor or Predictor()
    return prediction.LocalPredictorModel(
        predictor.radius, predictor.history, predictor.regularisation, predictor.gain
    )


def _root_of(variance: float) -> float:
    """The RMS of a variance that a difference of two made (0 for round-off below it)."""
    return math.sqrt(max(variance, 0.0))


def _petal_share(telescope, grid, model, residual) -> Term | None:
    """What of the budget's residual spectrum lies in the petal modes (`petal_modes`)."""
    fragments = telescope.pupil_fragments
    if not fragments or fragments < 2:
        return None
    obscuration = telescope.central_obscuration or 0.0
    weights = petal_modes.petal_filter(grid.fx, grid.fy, model.diameter, obscuration, fragments)
    return Term(
        "petal modes (a share of the terms above)",
        math.sqrt(grid.integrate(residual * weights)),
        f"the budget's residual spectrum W(f) in the {fragments - 1} petal modes, the pistons of "
        f"the {fragments} fragments the spider arms cut (orthonormal, free of piston, tip and "
        f"tilt; an annulus of central obscuration {obscuration:g} cut into equal sectors): "
        "(1 / A^2) int W(f) sum_k |M_k(f)|^2 df. Its limit: a petal is a step at each spider, "
        "and what the pyramid reads falsely there (the residual beyond the DM's band and the "
        "segments' steps, which a stationary spectrum holds only as an average) is not in it "
        "(PSI-Red's 30 s runs: 6.7 nm in the petal modes without pistons, 6.9 with them; Keck "
        "II's 18 s run with its pistons 53 nm)",
    )


def breakdown_terms(budget: ErrorBudget) -> dict:
    """The budget's values of the terms psisim's breakdown measures [nm] (`BREAKDOWN_TERMS`),
    ``other`` the quadrature sum of its remaining terms, and its total, as ``budget_<term>_nm``."""
    values = {term.name: term.wfe_nm for term in budget.terms}
    result = {f"budget_{key}_nm": values.get(name, 0.0) for key, name in BREAKDOWN_TERMS.items()}
    result["budget_other_nm"] = math.sqrt(
        sum(value**2 for name, value in values.items() if name not in BREAKDOWN_TERMS.values())
    )
    result["budget_total_nm"] = budget.total_wfe_nm
    return result


def budget_tables(budget: ErrorBudget, separations=(2, 3, 5, 10, 20, 40, 60)) -> list:
    """The budget as titled astropy Tables: terms, totals and Strehl, contrast at a few points."""
    from astropy.table import Table

    system = budget.system
    terms = Table(
        {
            "term": [t.name for t in budget.terms],
            "WFE (nm)": [t.wfe_nm for t in budget.terms],
            "formula": [t.formula for t in budget.terms],
        }
    )
    terms["WFE (nm)"].format = ".1f"
    terms.meta["title"] = (
        f"AO error budget of {system.name} in {budget.scenario.name}, guide star "
        f"{system.wfs.band} = {budget.magnitude:g}"
    )
    quantities = ["total (quadrature)", "total on the primary (half)"]
    values = [budget.total_wfe_nm, budget.total_on_primary_nm]
    units = ["nm", "nm"]
    notes = ["", ""]
    if system.budget.reference_total is not None:
        quantities.append("published total")
        values.append(system.budget.reference_total.to_value(u.nm))
        units.append("nm")
        notes.append(system.budget.reference_source or "")
    if budget.petal is not None:
        quantities.append("in the petal modes (a share of the total)")
        values.append(budget.petal.wfe_nm)
        units.append("nm")
        notes.append(budget.petal.formula)
    for wavelength, strehl in budget.strehl.items():
        quantities.append(f"Strehl at {wavelength:g} um")
        values.append(strehl)
        units.append("")
        notes.append("extended Marechal, exp(-(2 pi sigma / lambda)^2)")
    quantities.append("r0 at 500 nm")
    values.append(budget.r0_500nm_m)
    units.append("m")
    notes.append("0.98 lambda / seeing")
    totals = Table({"quantity": quantities, "value": values, "unit": units, "note": notes})
    totals["value"].format = ".4g"
    totals.meta["title"] = "Totals"
    shown = [s for s in separations if s <= budget.separation_lambda_d[-1]]
    index = [int(np.argmin(np.abs(budget.separation_lambda_d - s))) for s in shown]
    contrast = Table(
        {
            "separation (lambda/D)": budget.separation_lambda_d[index],
            "raw contrast": budget.contrast[index],
        }
    )
    contrast["separation (lambda/D)"].format = "g"
    contrast["raw contrast"].format = ".3e"
    contrast.meta["title"] = (
        f"Analytic raw coronagraphic contrast at {system.science.wavelength.to_value(u.um):g} um "
        "(residual halo over the stellar peak, ideal coronagraph)"
    )
    return [terms, totals, contrast]


def budget_json(budget: ErrorBudget) -> dict:
    """The JSON document of ``psidesign budget``."""
    reference = budget.system.budget.reference_total
    return {
        "system": budget.system.name,
        "scenario": budget.scenario.name,
        "guide_star_magnitude": budget.magnitude,
        "terms": [{"name": t.name, "wfe_nm": t.wfe_nm, "formula": t.formula} for t in budget.terms],
        "total_wfe_nm": budget.total_wfe_nm,
        "total_on_primary_nm": budget.total_on_primary_nm,
        "petal_modes": None
        if budget.petal is None
        else {"wfe_nm": budget.petal.wfe_nm, "formula": budget.petal.formula},
        "reference_total_wfe_nm": None if reference is None else reference.to_value(u.nm),
        "reference_source": budget.system.budget.reference_source,
        "strehl": {f"{wavelength:g}": value for wavelength, value in budget.strehl.items()},
        "r0_500nm_m": budget.r0_500nm_m,
        "photons_per_subaperture": budget.photons_per_subaperture,
        "contrast_curve": [
            {"separation_lambda_d": float(s), "contrast": float(c)}
            for s, c in zip(budget.separation_lambda_d, budget.contrast, strict=True)
        ],
    }
