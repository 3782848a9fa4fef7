"""The modulated pyramid wavefront sensor: where its faces put the pupil images, the optics that
make its detector frame (`PyramidOptics`) and the estimator that turns a frame into slopes
(`PyramidEstimator`), HCIPy's WavefrontSensorOptics / WavefrontSensorEstimator split.

Faces: a ``pyramid_faces``-sided pyramid (4, as the paper simulates, or 3, the PSI-Red design's own
sensor, paper section 2.3) puts one pupil image per face where
`psidesign.first_order.wfs.pupil_layout` places it on a frame twice the pupil separation across:
four on a square of side ``pupil_separation_px``, three on an equilateral triangle of that side,
centred by their bounding box. Faces are numbered counter-clockwise from +x: A, B, C, D in the
(+,+), (-,+), (-,-), (+,-) quadrants; top, bottom left, bottom right for three.

Reference optics from stock HCIPy: `hcipy.PyramidWavefrontSensorOptics` behind
`hcipy.ModulatedPyramidWavefrontSensorOptics` with its default method (a tilted input for each of
the modulation positions), the modulation radius given in lambda/D at the WFS wavelength; the
3-sided pyramid is the same optics with its own surface (`pyramid_surface`). The pupil images,
``pupil_px`` across, fall on an output grid of the same pixel size as the pupil grid; with
``optics_oversampling`` = b the pupil grid has b samples per detector pixel across, and the output
is binned b x b onto the detector.

Slopes as in the paper (section 3.1): a circular region of ``pupil_px`` pixels diameter is cut
around each pupil image, the intensities I_j are normalised by their mean total over the region,
and each slope is the sum of the faces' intensities weighted by the direction of their pupil
image (`slope_weights`). For four faces this is the paper's
    s_x = (A + D - B - C) / <A + B + C + D>,   s_y = (A + B - C - D) / <A + B + C + D>;
for three (top a, bottom left b, bottom right c) the standard 3-sided combination of Schatz et al.
2021 (JATIS 7(4), 049001), s_x = (c - b) / <a + b + c>, s_y = (a - (b + c) / 2) / <a + b + c>,
each to within a constant the reconstructor absorbs. The slopes of a flat wavefront are subtracted
and the mean of each is removed.
"""

from __future__ import annotations

import math

import hcipy
import numpy as np

from psidesign.first_order.wfs import pupil_layout
from psisim.wavefront_sensing.detector import WavefrontSensorDetector


def pupil_offsets_px(config) -> np.ndarray:
    """Each face's pupil-image centre from the frame centre, (faces, 2) as (x, y) in detector
    pixels, counter-clockwise from +x (see the module docstring), where psidesign lays them out.
    The 3-sided triangle's height is irrational, so its images are not all registered to whole
    pixels; registering them would break the pyramid's 3-fold symmetry (a face's tilt sets both
    where its light goes and where its edges are), so they are left where the layout puts them."""
    frame = 2 * config.pupil_separation_px
    layout = pupil_layout(config.pyramid_faces, config.pupil_px, config.pupil_separation_px, frame)
    offsets = np.array(layout.centres_px) - frame / 2
    centred = offsets - offsets.mean(axis=0)
    return offsets[np.argsort(np.arctan2(centred[:, 1], centred[:, 0]) % (2 * np.pi))]


def pupil_origins(config) -> list[tuple[int, int]]:
    """Detector pixel (row, column) of the first corner of the ``pupil_px`` square cut around
    each face's pupil image."""
    n, size = 2 * config.pupil_separation_px, config.pupil_px
    return [
        (round(n / 2 + y - size / 2), round(n / 2 + x - size / 2))
        for x, y in pupil_offsets_px(config)
    ]


def slope_weights(offsets: np.ndarray) -> np.ndarray:
    """The slopes as weighted sums of the faces' intensities, (2, faces): each face weighted by
    the direction of its pupil image from the images' centroid, each axis scaled to at most 1
    (four faces: the paper's signs; three: Schatz et al.'s combination)."""
    centred = np.asarray(offsets, float) - np.mean(offsets, axis=0)
    weights = centred.T / np.max(np.abs(centred), axis=0)[:, None]
    return np.where(np.abs(weights) < 1e-12, 0.0, weights)


def pyramid_surface(offsets_m: np.ndarray, refractive_index: float):
    """The surface [m] of a pyramid whose faces send the light to pupil images at ``offsets_m``
    (faces, 2) [m] in the output plane, as a function of a focal grid for `hcipy.Field`:
    min_j(o_j . r) / (n - 1), face j the plane where o_j . r is least; for four faces at
    (+-s/2, +-s/2) it is HCIPy's own -s (|x| + |y|) / (2 (n - 1)). The sign is HCIPy's
    propagation's, checked: the flat frame's light falls in the layout's circles (tested)."""

    def surface(grid):
        heights = np.min([o[0] * grid.x + o[1] * grid.y for o in offsets_m], axis=0)
        return hcipy.Field(heights / (refractive_index - 1), grid)

    return surface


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


class PyramidOptics:
    """The modulated pyramid's optics, from stock HCIPy: pupil wavefront -> detector frame.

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
        if config.pyramid_faces != 4:  # HCIPy's optics with this pyramid's surface
            offsets = pupil_offsets_px(config) * config.diameter / config.pupil_px
            index = optics._refractive_index(config.wfs_wavelength)
            surface = pyramid_surface(offsets, index)
            optics.pyramid = hcipy.SurfaceApodizer(surface(optics.focal_grid), index)
        self.optics = hcipy.ModulatedPyramidWavefrontSensorOptics(
            optics,
            modulation,
            config.modulation_steps,
            fast_modulation_method=fast_modulation_method,
        )
        if config.pyramid_faces != 4 and fast_modulation_method:
            # HCIPy's shifted pyramids, as it makes them (supersampled 4x), of this surface.
            self.optics._pyramid_apodizers = [
                hcipy.SurfaceApodizer(
                    hcipy.Field(
                        hcipy.evaluate_supersampled(
                            surface, optics.focal_grid.shifted(2 * position), 4
                        ),
                        optics.focal_grid,
                    ),
                    index,
                )
                for position in self.optics.modulation_positions
            ]

    def image(self, wavefront: hcipy.Wavefront) -> np.ndarray:
        """Noiseless frame: the fraction of the input power on each detector pixel, averaged over
        the modulation (it sums to about 1 for a unit-power input; HCIPy's ``power`` is the
        intensity times the pixel area)."""
        frames = self.optics.forward(wavefront)
        image = sum(np.asarray(frame.power) for frame in frames) / len(frames)
        return bin_to_detector(image[None], self.config.optics_oversampling)[0]


class PyramidEstimator:
    """The pyramid's estimator: detector frame -> slopes, with photon noise; the same for every
    engine.

    ``reference_slopes`` (the slopes of a flat wavefront) is set by the calibration.
    """

    def __init__(self, config):
        self.config = config
        self.weights = slope_weights(pupil_offsets_px(config))
        self._indices = self._subaperture_indices()
        self.detector = WavefrontSensorDetector(config)
        self.reference_slopes = None

    @property
    def measurements(self) -> int:
        """Slopes per frame: x and y of each valid sub-aperture."""
        return 2 * self._indices.shape[1]

    def _subaperture_indices(self) -> np.ndarray:
        """Flat detector indices of the valid sub-apertures (a circle of ``pupil_px`` diameter)
        in each face's pupil image; shape (faces, n)."""
        n, size = 2 * self.config.pupil_separation_px, self.config.pupil_px
        inside = self._valid_subapertures()
        index = np.arange(n * n).reshape(n, n)
        return np.array(
            [index[y0 : y0 + size, x0 : x0 + size][inside] for y0, x0 in pupil_origins(self.config)]
        )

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
        """The intensities of the valid sub-apertures in each face's pupil image, (faces, n)."""
        return np.asarray(image)[self._indices]

    def raw_slopes(self, image: np.ndarray, rng: np.random.Generator | None = None):
        """Normalised x and y slopes of the valid sub-apertures (before reference subtraction).

        With ``rng``, the intensities are first read by the detector for the configured photons
        per frame (`psisim.wavefront_sensing.detector`: photon noise, and with a detector its own
        noise and the background; drawn only for the pixels the slopes use).
        """
        intensities = self._pupil_intensities(image)
        if rng is not None:
            intensities = self.detector.read(intensities * self.config.photons_per_frame, rng)
        total = np.mean(intensities.sum(axis=0))
        if total <= 0:
            return np.zeros(self.measurements)
        return (self.weights @ intensities).ravel() / total

    def slopes_derivative(self, image: np.ndarray, changes: np.ndarray) -> np.ndarray:
        """First-order change of `raw_slopes` (noiseless) at ``image`` for changes of the image,
        shape (B, pixels) -> (slopes, B): the quotient rule on s = (weights . I) / <sum I>."""
        intensities = self._pupil_intensities(image)
        total = np.mean(intensities.sum(axis=0))
        difference = np.moveaxis(np.asarray(changes)[:, self._indices], 0, -1)  # (faces, n, B)
        change_of_total = np.mean(difference.sum(axis=0), axis=0)  # (B,)
        numerator = (self.weights @ intensities).ravel()[:, None]
        change = np.tensordot(self.weights, difference, axes=(1, 0)).reshape(-1, len(changes))
        return change / total - numerator * change_of_total / total**2

    def slopes(self, image: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Slopes with the flat-wavefront reference and each axis's mean removed."""
        return self.slopes_and_means(image, rng)[: self.measurements]

    def slopes_and_means(self, image: np.ndarray, rng: np.random.Generator | None = None):
        """What the loops read of a frame: the slopes as `slopes` gives them, then the two
        means removed from them (x, y: the tip/tilt the pyramid sees)."""
        slopes = self.raw_slopes(image, rng) - self.reference_slopes
        half = slopes.size // 2
        means = np.array([slopes[:half].mean(), slopes[half:].mean()])
        slopes[:half] -= means[0]
        slopes[half:] -= means[1]
        return np.concatenate([slopes, means])
