"""Spatial power spectrum of the residual wavefront after AO correction (Fourier model).

A Fourier-domain model in the manner of Rigaut, Veran & Lai (1998, SPIE 3353, 1038) and of
PAOLA/TIPTOP-type tools, for frozen-flow layers (Cn^2 fraction c_i, wind velocity v_i), written
here for one layer (the spectra of several are the c_i-weighted sums):

- what the DM's least-squares fit of the turbulence leaves (fitting; `psidesign.budget.dm_fitting`,
  its Gaussian influence functions, for the band |fx|, |fy| < 1 / (2 d), d the projected actuator
  pitch), and, for a reconstructor that controls a narrower band (a modal one keeping a share of
  the DM's modes), the whole turbulence between the two bands;
- inside it, the turbulence left by the loop, W(f) |E(f . v)|^2 (servo-lag);
- the aliasing of the spectrum beyond the reconstructor's sampling d_r into the band, for the
  modulated pyramid, sum over k != 0 of (s(f_k) / s(f))^2 sinc^2(d_r f_kx) sinc^2(d_r f_ky)
  W(f_k) |N(f_k . v)|^2 with f_k = f + k / d_r and s the pyramid's sensitivity (a slope sensor's
  below f_s, 1 above, as for the noise below; a slope sensor's (f . f_k)^2 / |f|^4 would
  amplify the aliasing at low f as the pyramid does not). The reconstructor returns one command
  per actuator of the band it controls: whatever finer sampling the pyramid has (PSI-Red's 156
  pixels for 120 actuators), what lies between the controlled band's edge 1 / (2 d_r) and the
  pyramid's Nyquist is read into the band as a sensor of pitch d_r would read it (d_r = d for a
  zonal reconstructor; this is how TIPTOP models a pyramid, with sub-apertures of the DM's
  pitch, Neichel et al. 2024, SPIE 13097, 130972Y);
- the photon noise of a modulated pyramid of modulation radius m lambda / D: a slope sensor of
  gradient noise sigma_g (rad/m) per sub-aperture below f_s = (pi / 2) m / D, where its phase
  sensitivity (2 / pi) f D / m reaches 1, and a phase sensor of that unit sensitivity above it
  (Verinaud 2004, Opt. Commun. 233, 27): sigma_g^2 d_s^2 / (4 pi^2 min(|f|, f_s)^2) times the
  loop's noise gain;
- random static segment pistons of RMS sigma on segments of area A_s, sigma^2 |S(f)|^2 / A_s
  with S the transform of the pupil's hexagonal segment (or of a square of that area;
  `psidesign.budget.static_aberrations.segment_spectrum`): outside the controlled band as it
  is, inside it only what the pyramid aliases from beyond the reconstructor's sampling (the
  integrator removes a static error it measures).

All spectra are returned in nm^2 m^2 of wavefront on a regular grid of spatial frequencies, so
they can be summed, integrated (sum x step^2) or turned into a coronagraphic halo.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from psidesign.budget import control_loop, dm_fitting, static_aberrations, turbulence

_NM_PER_RAD_500 = 500.0 / (2 * np.pi)  # nm of wavefront per radian of phase at 500 nm


@dataclass(frozen=True)
class AOModel:
    """The inputs of the Fourier model, as plain SI floats (m, Hz, m/s, nm).

    Attributes
    ----------
    diameter : float
        Telescope diameter D [m].
    actuator_pitch : float
        The pitch d_r [m] of the band the reconstructor controls, |fx|, |fy| < 1 / (2 d_r): the
        projected actuator pitch d, or for a modal reconstructor keeping a share c of the DM's
        modes (smoothest first) d / sqrt(c).
    wfs_pitch : float
        WFS sampling on the pupil d_s [m] (D / pixels across the pupil): the photon noise's.
    r0 : float
        Fried parameter at 500 nm [m].
    outer_scale : float
        L0 [m].
    layers : tuple of (fraction, vx, vy)
        Cn^2 fraction and wind velocity [m/s] of each frozen-flow layer.
    frame_rate, gain, delay_frames
        The integrator (see `psidesign.budget.control_loop`).
    slope_noise : float
        RMS of the measured phase gradient per sub-aperture, sigma_g [rad/m at the WFS
        wavelength], in the slope regime.
    modulation_radius_lambda_d : float
        The pyramid's modulation radius m [lambda/D]: its response saturates above
        f_s = (pi / 2) m / D.
    wfs_wavelength : float
        [m].
    segment_piston : float
        RMS wavefront error of the segment pistons [nm].
    segment_area : float
        Area of one segment [m^2] (0 when there are no segments).
    segment_size : float or None
        The hexagonal segments' size corner to corner [m]; None: squares of ``segment_area``.
    """

    diameter: float
    actuator_pitch: float
    wfs_pitch: float
    r0: float
    outer_scale: float
    layers: tuple[tuple[float, float, float], ...]
    frame_rate: float
    gain: float
    delay_frames: int
    slope_noise: float
    wfs_wavelength: float
    modulation_radius_lambda_d: float
    segment_piston: float = 0.0
    segment_area: float = 0.0
    segment_size: float | None = None
    #: The DM's own actuator pitch d [m] (0: ``actuator_pitch``) and influence coupling.
    dm_pitch: float = 0.0
    coupling: float = 0.15

    @property
    def mirror_pitch(self) -> float:
        """The DM's actuator pitch d [m]."""
        return self.dm_pitch or self.actuator_pitch

    @property
    def cutoff(self) -> float:
        """Edge of the controlled band, 1 / (2 d) [cycles/m]."""
        return 1 / (2 * self.actuator_pitch)


@dataclass(frozen=True)
class FrequencyGrid:
    """A square grid of spatial frequencies [cycles/m], symmetric about 0."""

    fx: np.ndarray
    fy: np.ndarray
    step: float

    @property
    def radius(self) -> np.ndarray:
        return np.hypot(self.fx, self.fy)

    def integrate(self, spectrum: np.ndarray) -> float:
        return float(np.sum(spectrum) * self.step**2)


def make_grid(model: AOModel, extent: float = 2.0, oversampling: int = 2) -> FrequencyGrid:
    """A grid of step 1 / (oversampling D) out to ``extent`` times the controlled band's edge."""
    step = 1 / (oversampling * model.diameter)
    half = int(np.ceil(extent * model.cutoff / step))
    axis = np.arange(-half, half + 1) * step
    fx, fy = np.meshgrid(axis, axis)
    return FrequencyGrid(fx, fy, step)


def controlled(grid: FrequencyGrid, model: AOModel) -> np.ndarray:
    """Mask of the spatial frequencies the DM corrects."""
    return (np.abs(grid.fx) < model.cutoff) & (np.abs(grid.fy) < model.cutoff)


def turbulence_nm2(fx, fy, model: AOModel) -> np.ndarray:
    """The von Karman spectrum of the turbulence's wavefront at (fx, fy) [nm^2 m^2]."""
    psd = turbulence.phase_psd(np.hypot(fx, fy), model.r0, model.outer_scale)
    return psd * _NM_PER_RAD_500**2


def fitting_psd(grid: FrequencyGrid, model: AOModel) -> np.ndarray:
    """What the DM's least-squares fit leaves (`psidesign.budget.dm_fitting`), and the whole
    turbulence inside the DM's band but outside the band the reconstructor controls."""
    pitch = model.mirror_pitch
    left = dm_fitting.residual_psd(
        grid.fx, grid.fy, pitch, model.coupling, model.r0, model.outer_scale, model.diameter
    )
    in_mirror_band = (np.abs(grid.fx) < 0.5 / pitch) & (np.abs(grid.fy) < 0.5 / pitch)
    uncontrolled = in_mirror_band & ~controlled(grid, model)
    return np.where(
        uncontrolled, turbulence_nm2(grid.fx, grid.fy, model), left * _NM_PER_RAD_500**2
    )


def _layer_average(transfer, fx, fy, model: AOModel) -> np.ndarray:
    """Cn^2-weighted mean over the layers of a loop transfer at temporal frequency f . v."""
    return sum(
        fraction * transfer(fx * vx + fy * vy, model.frame_rate, model.gain, model.delay_frames)
        for fraction, vx, vy in model.layers
    )


def servo_psd(grid: FrequencyGrid, model: AOModel) -> np.ndarray:
    """The turbulence inside the band left by the loop: W(f) |E(f . v)|^2."""
    left = _layer_average(control_loop.rejection, grid.fx, grid.fy, model)
    inside = controlled(grid, model)
    return np.where(inside, turbulence_nm2(grid.fx, grid.fy, model) * left, 0.0)


def pyramid_sensitivity(frequency: np.ndarray, model: AOModel) -> np.ndarray:
    """The modulated pyramid's phase sensitivity at spatial frequencies |f| [1/m]: a slope
    sensor's, |f| / f_s, below `saturation_frequency` f_s, 1 above it (Verinaud 2004, Opt.
    Commun. 233, 27; Conan's filter in TIPTOP), as a scalar sensor."""
    return np.minimum(np.asarray(frequency, float) / saturation_frequency(model), 1.0)


def aliasing_orders(grid: FrequencyGrid, model: AOModel, spectrum):
    """Each aliasing order k != 0 of a spectrum (a function of fx, fy [nm^2 m^2]) beyond the
    reconstructor's sampling d_r into the band, as the pyramid reads it: yields, for the points
    of the band (`controlled`, flattened), f_k = f + k / d_r and (s(f_k) / s(f))^2
    sinc^2(d_r f_kx) sinc^2(d_r f_ky) spectrum(f_k), with s the pyramid's sensitivity
    (`pyramid_sensitivity`: what it measures of f_k is read as f); below 1 / D (piston and tilt)
    nothing is reconstructed."""
    inside = controlled(grid, model)
    fx, fy = grid.fx[inside], grid.fy[inside]
    read = pyramid_sensitivity(np.hypot(fx, fy), model)
    reconstructed = np.hypot(fx, fy) >= 1 / model.diameter
    sampling = model.actuator_pitch
    spacing = 1 / sampling
    orders = _ALIASING_ORDERS
    for m in range(-orders, orders + 1):
        for n in range(-orders, orders + 1):
            if m == 0 and n == 0:
                continue
            kx, ky = fx + m * spacing, fy + n * spacing
            measured = pyramid_sensitivity(np.hypot(kx, ky), model)
            projection = np.divide(
                measured**2, read**2, where=reconstructed, out=np.zeros_like(read)
            )
            averaging = np.sinc(sampling * kx) ** 2 * np.sinc(sampling * ky) ** 2
            yield kx, ky, projection * averaging * spectrum(kx, ky)


def in_band(grid: FrequencyGrid, model: AOModel, values: np.ndarray) -> np.ndarray:
    """A spectrum on the grid from its ``values`` on the band's points (`controlled`,
    flattened), 0 outside it."""
    result = np.zeros_like(grid.fx)
    result[controlled(grid, model)] = values
    return result


def _aliased(grid: FrequencyGrid, model: AOModel, spectrum, temporal) -> np.ndarray:
    """The `aliasing_orders` of a spectrum summed, each through the loop's transfer
    ``temporal`` (a function of f_kx, f_ky)."""
    total = sum(
        weight * temporal(kx, ky) for kx, ky, weight in aliasing_orders(grid, model, spectrum)
    )
    return in_band(grid, model, total)


_ALIASING_ORDERS = 3


def aliasing_psd(grid: FrequencyGrid, model: AOModel) -> np.ndarray:
    """Spectrum beyond the reconstructor's sampling aliased into the band by the pyramid, in
    closed loop."""
    return _aliased(
        grid,
        model,
        lambda kx, ky: turbulence_nm2(kx, ky, model),
        lambda kx, ky: _layer_average(control_loop.noise_transfer, kx, ky, model),
    )


def saturation_frequency(model: AOModel) -> float:
    """f_s = (pi / 2) m / D [1/m]: above it the pyramid reads phase, not slope."""
    return np.pi / 2 * model.modulation_radius_lambda_d / model.diameter


def measurement_noise_psd(grid: FrequencyGrid, model: AOModel) -> np.ndarray:
    """Photon noise of one frame's pyramid measurements reconstructed into the band, before the
    loop: the slope regime's sigma_g^2 d_s^2 / (4 pi^2 f^2) below `saturation_frequency`,
    constant above it (the response saturates: a slope sensor's model there would be
    optimistic); white in time."""
    f2 = np.minimum(grid.radius, saturation_frequency(model)) ** 2
    keep = controlled(grid, model) & (grid.radius >= 1 / model.diameter)  # no piston, no tilt
    phase = np.divide(
        model.slope_noise**2 * model.wfs_pitch**2,
        4 * np.pi**2 * f2,
        where=keep,
        out=np.zeros_like(f2),
    )
    return phase * (model.wfs_wavelength * 1e9 / (2 * np.pi)) ** 2


def noise_psd(grid: FrequencyGrid, model: AOModel) -> np.ndarray:
    """`measurement_noise_psd` after the integrator: times its noise gain."""
    gain = control_loop.noise_gain(model.frame_rate, model.gain, model.delay_frames)
    return measurement_noise_psd(grid, model) * gain


def _piston_spectrum(fx, fy, model: AOModel) -> np.ndarray:
    shape = static_aberrations.segment_spectrum(fx, fy, model.segment_area, model.segment_size)
    return model.segment_piston**2 * model.segment_area * shape


def piston_psd(grid: FrequencyGrid, model: AOModel) -> np.ndarray:
    """Random static segment pistons (`_piston_spectrum`): outside the controlled band
    their spectrum itself; inside it, where the integrator removes what the WFS measures, the
    part beyond the reconstructor's sampling that the pyramid aliases into the band (a static
    error: the loop's transfer at zero frequency is 1)."""
    if model.segment_piston == 0 or model.segment_area == 0:
        return np.zeros_like(grid.fx)
    outside = np.where(controlled(grid, model), 0.0, _piston_spectrum(grid.fx, grid.fy, model))
    aliased = _aliased(
        grid, model, lambda kx, ky: _piston_spectrum(kx, ky, model), lambda kx, ky: 1.0
    )
    return outside + aliased


def azimuthal_mean(grid: FrequencyGrid, spectrum: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Mean of a spectrum on annuli of width one grid step around each radius [cycles/m]."""
    radius = grid.radius
    means = np.empty(len(radii))
    for index, r in enumerate(radii):
        ring = np.abs(radius - r) < grid.step
        means[index] = spectrum[ring].mean()
    return means
