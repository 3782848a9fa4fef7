"""The modulated 4-sided pyramid wavefront sensor, its photon noise and its slopes.

Reference implementation from stock HCIPy: `hcipy.PyramidWavefrontSensorOptics` behind
`hcipy.ModulatedPyramidWavefrontSensorOptics` with its default method (a tilted input for each of
the modulation positions), the modulation radius given in lambda/D at the WFS wavelength. The four
pupil images, ``pupil_px`` across with centres ``pupil_separation_px`` apart, fall on an output
grid of the same pixel size as the pupil grid; with ``optics_oversampling`` = b the pupil grid has
b samples per detector pixel across, and the output is binned b x b onto the detector.

Slopes as in the paper (section 3.1): a circular region of ``pupil_px`` pixels diameter is cut
around each pupil image; with A, B, C, D the images in the (+,+), (-,+), (-,-), (+,-) quadrants and
the intensities normalised by their mean total over the region,
    s_x = (A + D - B - C) / <A + B + C + D>,   s_y = (A + B - C - D) / <A + B + C + D>;
the slopes of a flat wavefront are subtracted and the mean of each is removed.
"""

from __future__ import annotations

import math

import hcipy
import numpy as np

#: The slopes as signed sums of the pupil images A, B, C, D: s_x = A + D - B - C,
#: s_y = A + B - C - D (paper section 3.1), before normalisation.
_SLOPE_SIGNS = np.array([[1.0, -1.0, -1.0, 1.0], [1.0, 1.0, -1.0, -1.0]])


def make_output_grid(config) -> hcipy.Grid:
    """The pyramid's output grid at the optics' sampling: square, twice the pupil separation
    across (``optics_oversampling`` samples per detector pixel)."""
    pixel = config.diameter / config.optics_px
    size = 2 * config.pupil_separation_px * config.optics_oversampling
    return hcipy.make_pupil_grid(size, size * pixel)


def bin_to_detector(images, oversampling: int, xp=np, shape: tuple[int, int] | None = None):
    """Sum b x b blocks of flat images (B, rows x columns) into detector frames; ``shape`` is
    (rows, columns) at the optics' sampling, square when not given."""
    if oversampling == 1:
        return images
    count = len(images)
    rows, columns = shape or (math.isqrt(images.shape[1]),) * 2
    b = oversampling
    blocks = images.reshape(count, rows // b, b, columns // b, b)
    return xp.sum(blocks, axis=(2, 4)).reshape(count, -1)


class PyramidWFS:
    """A modulated pyramid WFS producing noisy frames and slopes.

    Parameters
    ----------
    config : SimulationConfig
    pupil_grid : hcipy.Grid
    fast_modulation_method : bool
        HCIPy's shifted-pyramid modulation instead of tilted inputs.
    """

    def __init__(self, config, pupil_grid, fast_modulation_method: bool = False):
        self.config = config
        self.output_grid = make_output_grid(config)
        separation = config.pupil_separation_px * config.diameter / config.pupil_px  # m
        optics = hcipy.PyramidWavefrontSensorOptics(
            pupil_grid,
            self.output_grid,
            separation=separation,
            pupil_diameter=config.diameter,
            wavelength_0=config.wfs_wavelength,
        )
        modulation = config.modulation_radius_lambda_d * config.wfs_wavelength / config.diameter
        self.optics = hcipy.ModulatedPyramidWavefrontSensorOptics(
            optics,
            modulation,
            config.modulation_steps,
            fast_modulation_method=fast_modulation_method,
        )
        self._indices = self._subaperture_indices()
        self.reference_slopes = None

    def pupil_origins(self) -> list[tuple[int, int]]:
        """Detector pixel (row, column) of the first corner of the ``pupil_px`` square cut around
        each of the four pupil images A, B, C, D."""
        n, size = 2 * self.config.pupil_separation_px, self.config.pupil_px
        half = (size - 1) / 2
        origins = []
        for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
            x0 = round((n - 1) / 2 + sx * self.config.pupil_separation_px / 2 - half)
            y0 = round((n - 1) / 2 + sy * self.config.pupil_separation_px / 2 - half)
            origins.append((y0, x0))
        return origins

    def _subaperture_indices(self) -> np.ndarray:
        """Flat detector indices of the valid sub-apertures (a circle of ``pupil_px`` diameter)
        in each of the four pupil images A, B, C, D; shape (4, n)."""
        n, size = 2 * self.config.pupil_separation_px, self.config.pupil_px
        inside = self._valid_subapertures()
        index = np.arange(n * n).reshape(n, n)
        return np.array(
            [index[y0 : y0 + size, x0 : x0 + size][inside] for y0, x0 in self.pupil_origins()]
        )

    def image(self, wavefront: hcipy.Wavefront) -> np.ndarray:
        """Noiseless frame: the fraction of the input power on each detector pixel, averaged over
        the modulation (it sums to about 1 for a unit-power input; HCIPy's ``power`` is the
        intensity times the pixel area)."""
        frames = self.optics.forward(wavefront)
        image = sum(np.asarray(frame.power) for frame in frames) / len(frames)
        return bin_to_detector(image[None], self.config.optics_oversampling)[0]

    def slope_maps(self, slopes: np.ndarray) -> np.ndarray:
        """The x and y slopes as pupil maps, shape (2, pupil_px, pupil_px), NaN outside the valid
        sub-apertures."""
        inside = self._valid_subapertures()
        maps = np.full((2, *inside.shape), np.nan)
        maps[:, inside] = np.asarray(slopes).reshape(2, -1)
        return maps

    def _valid_subapertures(self) -> np.ndarray:
        """The circle of ``pupil_px`` diameter cut out of each pupil image, (pupil_px, pupil_px)."""
        size = self.config.pupil_px
        half = (size - 1) / 2
        y, x = np.mgrid[:size, :size]
        return np.hypot(x - half, y - half) <= size / 2

    def _pupil_intensities(self, image: np.ndarray) -> np.ndarray:
        """The intensities of the valid sub-apertures in the four pupil images, shape (4, n)."""
        return np.asarray(image)[self._indices]

    def raw_slopes(self, image: np.ndarray, rng: np.random.Generator | None = None):
        """Normalised x and y slopes of the valid sub-apertures (before reference subtraction).

        With ``rng``, the intensities are first turned into photon counts for the configured
        photons per frame (Poisson noise drawn only for the pixels the slopes use).
        """
        intensities = self._pupil_intensities(image)
        if rng is not None:
            intensities = rng.poisson(intensities * self.config.photons_per_frame).astype(float)
        total = np.mean(intensities.sum(axis=0))
        if total <= 0:
            return np.zeros(2 * self._indices.shape[1])
        return (_SLOPE_SIGNS @ intensities).ravel() / total

    def slopes_derivative(self, image: np.ndarray, changes: np.ndarray) -> np.ndarray:
        """First-order change of `raw_slopes` (noiseless) at ``image`` for changes of the image,
        shape (B, pixels) -> (slopes, B): the quotient rule on s = (signs . I) / <sum I>."""
        intensities = self._pupil_intensities(image)
        total = np.mean(intensities.sum(axis=0))
        difference = np.moveaxis(np.asarray(changes)[:, self._indices], 0, -1)  # (4, n, B)
        change_of_total = np.mean(difference.sum(axis=0), axis=0)  # (B,)
        numerator = (_SLOPE_SIGNS @ intensities).ravel()[:, None]
        change = np.tensordot(_SLOPE_SIGNS, difference, axes=(1, 0)).reshape(-1, len(changes))
        return change / total - numerator * change_of_total / total**2

    def slopes(self, image: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Slopes with the flat-wavefront reference and each axis's mean removed."""
        slopes = self.raw_slopes(image, rng) - self.reference_slopes
        half = slopes.size // 2
        slopes[:half] -= slopes[:half].mean()
        slopes[half:] -= slopes[half:].mean()
        return slopes
