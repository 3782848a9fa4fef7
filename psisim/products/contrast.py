"""Raw contrast curves with the small-sample (student-t) correction of Mawet et al. 2014 (ApJ
792, 97), computed as VIP-HCI's ``contrast_curve`` does for one frame (the paper's pipeline,
section 3.2).

At a separation r (pixels), n = floor(2 pi r / FWHM) apertures of diameter FWHM are placed on the
circle, one FWHM of arc apart, starting on the +x axis (VIP's ``noise_per_annulus``). Their fluxes
have a standard deviation s (VIP: ``np.std``, ddof = 0). The 5-sigma-equivalent threshold is

    tau = s * t.ppf(norm.cdf(5), n - 1) * sqrt(1 + 1/n)

(Mawet et al. 2014, eq. 9-10), and the raw contrast is tau over the stellar flux in the same
aperture on the unaberrated, off-axis PSF. The mean residual level is not added (a companion adds to
the halo; VIP 2.x also sets it to zero). No smoothing and no throughput correction: VIP smooths the
noise with a Savitzky-Golay filter by default (``smooth=True``) and divides by the algorithm
throughput measured with injected companions; the comparison in the tests turns smoothing off and
divides VIP's throughput back out.

Beside the curve, the mean coronagraphic intensity (the residual halo the error budget predicts):
the azimuthal mean of the image over an annulus one lambda/D wide at each separation, over the
peak of the off-axis PSF (an off-axis companion's, through the Lyot stop): `halo_profile`.

Apertures are summed with the fraction of each pixel inside the circle, from 16 x 16 sub-pixels
(photutils, which VIP uses, computes the exact overlap; they agree within 1% at 1 px radius).
Images follow HCIPy's and VIP's centring: the star on pixel (ny // 2, nx // 2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

SUPERSAMPLING = 16


def student_t_factor(n: int, sigma: float = 5.0) -> float:
    """t.ppf(norm.cdf(sigma), n - 1) sqrt(1 + 1/n): the threshold in units of the standard
    deviation for n resolution elements (34.4 at n = 6, 10.68 at n = 12, 5.63 at 62)."""
    if n < 2:
        raise ValueError(f"n = {n}: at least 2 resolution elements are needed")
    return float(stats.t.ppf(stats.norm.cdf(sigma), n - 1) * math.sqrt(1 + 1 / n))


def aperture_stamp(shape, centre, radius: float, supersampling: int = SUPERSAMPLING):
    """The pixels a circle covers: (row slice, column slice, fraction of each pixel inside).
    Pixel (i, j) spans [i - 1/2, i + 1/2] x [j - 1/2, j + 1/2]."""
    ny, nx = shape
    cy, cx = centre
    y0, y1 = max(0, math.floor(cy - radius)), min(ny, math.ceil(cy + radius) + 1)
    x0, x1 = max(0, math.floor(cx - radius)), min(nx, math.ceil(cx + radius) + 1)
    offsets = (np.arange(supersampling) + 0.5) / supersampling - 0.5
    yy = (np.arange(y0, y1)[:, None] + offsets[None, :]).ravel()
    xx = (np.arange(x0, x1)[:, None] + offsets[None, :]).ravel()
    inside = (yy[:, None] - cy) ** 2 + (xx[None, :] - cx) ** 2 <= radius**2
    fraction = inside.reshape(y1 - y0, supersampling, x1 - x0, supersampling).mean(axis=(1, 3))
    return slice(y0, y1), slice(x0, x1), fraction


def aperture_flux(frame: np.ndarray, centre, radius: float) -> float:
    """The flux of ``frame`` inside a circle (see `aperture_stamp`)."""
    rows, columns, fraction = aperture_stamp(frame.shape, centre, radius)
    return float(np.sum(frame[rows, columns] * fraction))


def star_position(shape) -> tuple[float, float]:
    """Where HCIPy's focal grids (and VIP's ``frame_center``) put the star: (ny // 2, nx // 2)."""
    return float(shape[0] // 2), float(shape[1] // 2)


def default_separations(shape, fwhm_px: float, step_px: float = 1.0) -> np.ndarray:
    """From one FWHM, every ``step_px`` pixels, while an aperture still fits in the frame."""
    cy, cx = star_position(shape)
    edge = min(cy, cx, shape[0] - 1 - cy, shape[1] - 1 - cx) - fwhm_px / 2
    return np.arange(fwhm_px, edge + 1e-9, step_px)


@dataclass(frozen=True)
class ContrastCurve:
    """A raw 5-sigma contrast curve of one frame; arrays over separation.

    Attributes
    ----------
    separation_px : the separations [pixels]
    contrast : the student-t corrected contrast
    noise : the standard deviation of the aperture fluxes (frame units)
    mean : their mean (the residual halo level; not part of the contrast)
    resolution_elements : n at each separation
    """

    separation_px: np.ndarray
    contrast: np.ndarray
    noise: np.ndarray
    mean: np.ndarray
    resolution_elements: np.ndarray


def contrast_curve(
    frame: np.ndarray,
    stellar_flux: float,
    fwhm_px: float,
    separations_px=None,
    centre=None,
    sigma: float = 5.0,
) -> ContrastCurve:
    """Raw contrast against separation for one frame (see the module docstring).

    Parameters
    ----------
    frame : ndarray (ny, nx)
        The coronagraphic image.
    stellar_flux : float
        Flux of the unaberrated, off-axis star in one FWHM aperture, in the frame's units.
    fwhm_px : float
        The resolution element [pixels].
    separations_px : array, optional
        Default `default_separations`.
    centre : (y, x), optional
        The star's position; default `star_position`.
    """
    frame = np.asarray(frame, dtype=float)
    cy, cx = star_position(frame.shape) if centre is None else centre
    if separations_px is None:
        separations_px = default_separations(frame.shape, fwhm_px)
    radius = fwhm_px / 2
    rows = {"noise": [], "mean": [], "n": []}
    for r in separations_px:
        n = math.floor(2 * math.pi * r / fwhm_px)
        angles = np.arange(n) * fwhm_px / r  # one FWHM of arc apart, as VIP
        fluxes = [
            aperture_flux(frame, (cy + r * math.sin(a), cx + r * math.cos(a)), radius)
            for a in angles
        ]
        rows["noise"].append(float(np.std(fluxes)))
        rows["mean"].append(float(np.mean(fluxes)))
        rows["n"].append(n)
    noise = np.array(rows["noise"])
    factors = np.array([student_t_factor(n, sigma) for n in rows["n"]])
    return ContrastCurve(
        np.asarray(separations_px, float),
        factors * noise / stellar_flux,
        noise,
        np.array(rows["mean"]),
        np.array(rows["n"]),
    )


def halo_profile(frames: np.ndarray, separations_px, width_px: float, centre=None) -> np.ndarray:
    """The azimuthal mean of ``frames`` ((ny, nx), or a stack (..., ny, nx)) over annuli
    ``width_px`` wide centred on each separation [pixels] (the module's docstring), in the
    frames' units: (S,) or (..., S). Each annulus is found once for the whole stack."""
    frames = np.asarray(frames, dtype=float)
    cy, cx = star_position(frames.shape[-2:]) if centre is None else centre
    y, x = np.indices(frames.shape[-2:])
    radius = np.hypot(y - cy, x - cx)
    return np.stack(
        [
            frames[..., np.abs(radius - r) < width_px / 2].mean(axis=-1)
            for r in np.asarray(separations_px)
        ],
        axis=-1,
    )


@dataclass(frozen=True)
class MedianContrast:
    """The per-exposure curves of a run and their median and 16th/84th percentiles.

    Attributes
    ----------
    separation_lambda_d, separation_arcsec : (S,)
    curves : (N, S), one raw contrast curve per exposure
    median, p16, p84 : (S,)
    exposure_s : float
    halos : (N, S) or None, each exposure's mean intensity over the off-axis PSF's peak
        (`halo_profile`); None for curves kept before it was
    """

    separation_lambda_d: np.ndarray
    separation_arcsec: np.ndarray
    curves: np.ndarray
    exposure_s: float
    halos: np.ndarray | None = None

    @property
    def halo_median(self) -> np.ndarray | None:
        """The median over the exposures of their mean intensity."""
        return None if self.halos is None else np.median(self.halos, axis=0)

    def halo_at(self, separation_lambda_d: float) -> float:
        """The median mean intensity at a separation, interpolated in log."""
        return log_interpolated(separation_lambda_d, self.separation_lambda_d, self.halo_median)

    @property
    def median(self) -> np.ndarray:
        return np.median(self.curves, axis=0)

    @property
    def p16(self) -> np.ndarray:
        return np.percentile(self.curves, 16, axis=0)

    @property
    def p84(self) -> np.ndarray:
        return np.percentile(self.curves, 84, axis=0)

    @property
    def n_exposures(self) -> int:
        return len(self.curves)

    def at(self, separation_lambda_d: float) -> float:
        """The median curve at a separation, interpolated in log contrast."""
        return log_interpolated(separation_lambda_d, self.separation_lambda_d, self.median)

    def to_dict(self) -> dict:
        """The JSON contract of ``psisim contrast``."""
        return {
            "separation_lambda_d": self.separation_lambda_d.tolist(),
            "separation_arcsec": self.separation_arcsec.tolist(),
            "contrast_median": self.median.tolist(),
            "contrast_p16": self.p16.tolist(),
            "contrast_p84": self.p84.tolist(),
            "n_exposures": self.n_exposures,
            "exposure_s": self.exposure_s,
        }


def log_interpolated(separation, separations, values) -> float:
    """``values`` at ``separation``, interpolated linearly in their logarithm."""
    return float(10 ** np.interp(separation, separations, np.log10(values)))


def median_contrast(
    exposures: np.ndarray,
    off_axis_psf: np.ndarray,
    frames: np.ndarray,
    pixel_lambda_d: float,
    pixel_arcsec: float,
    exposure_s: float,
) -> MedianContrast:
    """Contrast curves of coronagraphic exposures (N, ny, nx) and their median.

    ``off_axis_psf`` is the unaberrated PSF of one frame through the Lyot stop (an off-axis
    companion's image), in the units of one frame; ``frames`` the number of frames summed into each
    exposure, so the stellar flux of exposure i is frames[i] times its FWHM-aperture flux. The
    resolution element is lambda / D (Mawet et al. 2014 count elements of that size).
    """
    fwhm_px = 1 / pixel_lambda_d
    shape = exposures.shape[1:]
    separations = default_separations(shape, fwhm_px)
    flux_per_frame = aperture_flux(off_axis_psf, star_position(shape), fwhm_px / 2)
    curves = np.array(
        [
            contrast_curve(exposure, count * flux_per_frame, fwhm_px, separations).contrast
            for exposure, count in zip(exposures, frames, strict=True)
        ]
    )
    peak = float(np.max(off_axis_psf))
    counts = np.asarray(frames, float)[:, None]
    halos = halo_profile(exposures, separations, fwhm_px) / (counts * peak)
    return MedianContrast(
        separations * pixel_lambda_d, separations * pixel_arcsec, curves, exposure_s, halos
    )
