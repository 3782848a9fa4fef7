"""The modulated pyramid wavefront sensor: where its faces put the pupil images
(`PyramidGeometry`), the optics that make its detector frame (`PyramidOptics`, of
`PyramidParameters`) and the estimator that turns a frame into slopes (`PyramidEstimator`),
HCIPy's WavefrontSensorOptics / WavefrontSensorEstimator split, and the two as the loop reads them
(`PyramidSensor`).

Faces: a ``pyramid_faces``-sided pyramid (4, as the paper simulates, or 3, the PSI-Red design's own
sensor, paper section 2.3) puts one pupil image per face where
`psidesign.first_order.wfs.pupil_layout` places it on a frame twice the pupil separation across:
four on a square of side ``pupil_separation_px``, three on an equilateral triangle of that side,
centred by their bounding box. Faces are numbered counter-clockwise from +x: A, B, C, D in the
(+,+), (-,+), (-,-), (+,-) quadrants; top, bottom left, bottom right for three.

Reference optics from HCIPy's public pieces: `hcipy.PyramidWavefrontSensorOptics`'s focal grid,
spatial filter and propagators, modulated as `hcipy.ModulatedPyramidWavefrontSensorOptics`
modulates (by default a tilted input for each of the modulation positions), the modulation radius
given in lambda/D at the WFS wavelength; the 4-sided frames are stock HCIPy's bit for bit, and the
3-sided pyramid is the same optics with its own surface (`pyramid_surface`). The pupil images,
``pupil_px`` across, fall on an output grid of the same pixel size as the pupil grid; with
``optics_oversampling`` = b the pupil grid has b samples per detector pixel across, and the output
is binned b x b onto the detector.

Slopes as in the paper (section 3.1): a circular region of ``pupil_px`` pixels diameter is cut
around each pupil image, the intensities I_j are normalised by their mean total over the region,
and each slope is the sum of the faces' intensities weighted by the direction of their pupil
image (`slope_weights`). For four faces this is the paper's::

    s_x = (A + D - B - C) / <A + B + C + D>,   s_y = (A + B - C - D) / <A + B + C + D>;

for three (top a, bottom left b, bottom right c) the standard 3-sided combination of Schatz et al.
2021 (JATIS 7(4), 049001), s_x = (c - b) / <a + b + c>, s_y = (a - (b + c) / 2) / <a + b + c>,
each to within a constant the reconstructor absorbs. The slopes of a flat wavefront are subtracted
and the mean of each is removed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import hcipy
import numpy as np

from psidesign.first_order.wfs import pupil_layout
from psisim.optics.pupil_field import wavefront_of
from psisim.wavefront_sensing.detector import DetectorReadout

#: The pyramid's refractive index (HCIPy's default, given explicitly so that the surfaces made
#: here know it): only the surface's height depends on it, not the light's path.
REFRACTIVE_INDEX = 1.5


def _refractive_index(wavelength: float) -> float:
    return REFRACTIVE_INDEX


@dataclass(frozen=True)
class PyramidGeometry:
    """Where a pyramid's faces put the pupil images on its detector (see the module docstring).

    Parameters
    ----------
    faces : int
        3 or 4.
    pupil_px : int
        Pupil images' diameter [detector pixels].
    separation_px : int
        Side of the square (four faces) or triangle (three) of the images' centres [pixels]; the
        frame is twice it across.
    """

    faces: int
    pupil_px: int
    separation_px: int

    @classmethod
    def of(cls, config) -> PyramidGeometry:
        return cls(config.pyramid_faces, config.pupil_px, config.pupil_separation_px)

    @property
    def frame_px(self) -> int:
        return 2 * self.separation_px

    def offsets_px(self) -> np.ndarray:
        """Each face's pupil-image centre from the frame centre, (faces, 2) as (x, y) in
        detector pixels, counter-clockwise from +x, where psidesign lays them out. The 3-sided
        triangle's height is irrational, so its images are not all registered to whole pixels;
        registering them would break the pyramid's 3-fold symmetry (a face's tilt sets both where
        its light goes and where its edges are), so they are left where the layout puts them."""
        frame = self.frame_px
        layout = pupil_layout(self.faces, self.pupil_px, self.separation_px, frame)
        offsets = np.array(layout.centres_px) - frame / 2
        centred = offsets - offsets.mean(axis=0)
        return offsets[np.argsort(np.arctan2(centred[:, 1], centred[:, 0]) % (2 * np.pi))]

    def origins(self) -> list[tuple[int, int]]:
        """Detector pixel (row, column) of the first corner of the ``pupil_px`` square cut
        around each face's pupil image."""
        n, size = self.frame_px, self.pupil_px
        return [
            (round(n / 2 + y - size / 2), round(n / 2 + x - size / 2)) for x, y in self.offsets_px()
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


def four_sided_surface(separation: float, refractive_index: float):
    """HCIPy's 4-sided pyramid surface, -s (|x| + |y|) / (2 (n - 1)), written as HCIPy writes it
    (`hcipy.ModulatedPyramidWavefrontSensorOptics`), so that its masks are HCIPy's bit for bit."""

    def surface(grid):
        return hcipy.Field(
            -separation / (2 * (refractive_index - 1)) * (np.abs(grid.x) + np.abs(grid.y)), grid
        )

    return surface


@dataclass(frozen=True)
class PyramidParameters:
    """What the modulated pyramid's optics are made of.

    Parameters
    ----------
    geometry : PyramidGeometry
    diameter : float
        The telescope's [m] (the pupil grid's physical size).
    wavelength : float
        The WFS's [m].
    modulation_radius_lambda_d : float
        At ``wavelength``.
    modulation_steps : int
    optics_px : int
        Pupil-grid samples across the diameter.
    oversampling : int
        Samples of the optics per detector pixel across (`bin_to_detector`).
    """

    geometry: PyramidGeometry
    diameter: float
    wavelength: float
    modulation_radius_lambda_d: float
    modulation_steps: int
    optics_px: int
    oversampling: int

    @classmethod
    def of(cls, config) -> PyramidParameters:
        return cls(
            PyramidGeometry.of(config),
            config.diameter,
            config.wfs_wavelength,
            config.modulation_radius_lambda_d,
            config.modulation_steps,
            config.optics_px,
            config.optics_oversampling,
        )

    def output_grid(self) -> hcipy.Grid:
        """The pyramid's output grid at the optics' sampling: square, twice the pupil separation
        across (``oversampling`` samples per detector pixel)."""
        pixel = self.diameter / self.optics_px
        size = self.geometry.frame_px * self.oversampling
        return hcipy.make_pupil_grid(size, size * pixel)

    def modulation_positions(self) -> hcipy.CartesianGrid:
        """The tip/tilt of each modulation step [rad], on a circle of the modulation radius,
        as HCIPy places them (its mirror's tilt: half the beam's)."""
        modulation = self.modulation_radius_lambda_d * self.wavelength / self.diameter
        theta = np.linspace(0, 2 * np.pi, self.modulation_steps, endpoint=False)
        return hcipy.CartesianGrid(
            hcipy.UnstructuredCoords(
                (modulation / 2 * np.cos(theta), modulation / 2 * np.sin(theta))
            )
        )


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
    """The modulated pyramid's optics from HCIPy's public pieces: pupil wavefront -> frame.

    HCIPy's `PyramidWavefrontSensorOptics` gives the focal grid, the spatial filter and the two
    propagators; the modulation is HCIPy's `ModulatedPyramidWavefrontSensorOptics`'s, written
    here with the pyramid of ``geometry`` (HCIPy's own surface for four faces, so that the frames
    are stock HCIPy's bit for bit: tested against it): ``method`` ``"tilted"`` tilts the input
    by a `hcipy.TipTiltMirror` for each modulation position (HCIPy's default), ``"shifted"``
    multiplies the focal field by the pyramid shifted to each position (HCIPy's
    ``fast_modulation_method``; the masks, ``shifted_masks``, are what the fast engine computes
    with).

    Parameters
    ----------
    parameters : PyramidParameters
    pupil_grid : hcipy.Grid
    aperture : hcipy.Field
        For `frames` (the wavefronts of wavefront errors).
    method : str
        ``"tilted"`` or ``"shifted"``.
    """

    def __init__(self, parameters: PyramidParameters, pupil_grid, aperture=None, method="tilted"):
        if method not in ("tilted", "shifted"):
            raise ValueError(f"unknown modulation method {method!r}")
        self.parameters, self.method = parameters, method
        self.pupil_grid, self.aperture = pupil_grid, aperture
        geometry = parameters.geometry
        self.output_grid = parameters.output_grid()
        separation = geometry.separation_px * parameters.diameter / geometry.pupil_px  # m
        self.sensor = hcipy.PyramidWavefrontSensorOptics(
            pupil_grid,
            self.output_grid,
            separation=separation,
            pupil_diameter=parameters.diameter,
            wavelength_0=parameters.wavelength,
            refractive_index=_refractive_index,
        )
        self.focal_grid = self.sensor.focal_grid
        if geometry.faces == 4:
            surface = four_sided_surface(separation, REFRACTIVE_INDEX)
            self.pyramid = self.sensor.pyramid
        else:
            offsets = geometry.offsets_px() * parameters.diameter / geometry.pupil_px
            surface = pyramid_surface(offsets, REFRACTIVE_INDEX)
            self.pyramid = hcipy.SurfaceApodizer(surface(self.focal_grid), _refractive_index)
        self.modulation_positions = parameters.modulation_positions()
        self.tip_tilt_mirror = hcipy.TipTiltMirror(pupil_grid)
        self.shifted_masks = None
        if method == "shifted":
            # The factor of two: a mirror's tilt moves the beam twice as far (HCIPy's own).
            self.shifted_masks = [
                hcipy.SurfaceApodizer(
                    hcipy.Field(
                        hcipy.evaluate_supersampled(surface, self.focal_grid.shifted(2 * p), 4),
                        self.focal_grid,
                    ),
                    _refractive_index,
                )
                for p in self.modulation_positions
            ]

    @classmethod
    def of(cls, config, pupil_grid, aperture=None, method="tilted") -> PyramidOptics:
        return cls(PyramidParameters.of(config), pupil_grid, aperture, method)

    def modulated(self, wavefront: hcipy.Wavefront) -> list[hcipy.Wavefront]:
        """The output-plane wavefront of each modulation position."""
        sensor = self.sensor
        if self.method == "shifted":
            focal = sensor.spatial_filter(sensor.pupil_to_focal(wavefront))
            return [sensor.focal_to_pupil(mask(focal)) for mask in self.shifted_masks]
        outputs = []
        for point in self.modulation_positions.points:
            self.tip_tilt_mirror.actuators = point
            tilted = self.tip_tilt_mirror.forward(wavefront)
            focus = sensor.pupil_to_focal.forward(tilted)
            through = self.pyramid.forward(sensor.spatial_filter.forward(focus))
            outputs.append(sensor.focal_to_pupil.forward(through))
        return outputs

    def image(self, wavefront: hcipy.Wavefront) -> np.ndarray:
        """Noiseless frame: the fraction of the input power on each detector pixel, averaged over
        the modulation (it sums to about 1 for a unit-power input; HCIPy's ``power`` is the
        intensity times the pixel area)."""
        frames = self.modulated(wavefront)
        image = sum(np.asarray(frame.power) for frame in frames) / len(frames)
        return bin_to_detector(image[None], self.parameters.oversampling)[0]

    def frames(self, opd: np.ndarray) -> np.ndarray:
        """Noiseless frames for pupil wavefront errors [m], (B, pixels) -> (B, detector)."""
        wavelength = self.parameters.wavelength
        return np.array(
            [self.image(wavefront_of(self.aperture, self.pupil_grid, o, wavelength)) for o in opd]
        )


class PyramidEstimator:
    """The pyramid's estimator: detector frame -> slopes, with the detector's noise; the same
    for every engine.

    Parameters
    ----------
    geometry : PyramidGeometry
    photons_per_frame : float
        The star's photons on the sensor per frame.
    detector : DetectorReadout

    ``reference_slopes`` (the slopes of a flat wavefront) is set by the calibration.
    """

    def __init__(self, geometry: PyramidGeometry, photons_per_frame: float, detector):
        self.geometry = geometry
        self.photons_per_frame = photons_per_frame
        self.weights = slope_weights(geometry.offsets_px())
        #: Flat detector indices of the valid sub-apertures of each face's image, (faces, n).
        self.subapertures = self._subaperture_indices()
        self.detector = detector
        self.reference_slopes = None

    @classmethod
    def of(cls, config) -> PyramidEstimator:
        return cls(PyramidGeometry.of(config), config.photons_per_frame, DetectorReadout.of(config))

    @property
    def measurements(self) -> int:
        """Slopes per frame: x and y of each valid sub-aperture."""
        return 2 * self.subapertures.shape[1]

    def _subaperture_indices(self) -> np.ndarray:
        """Flat detector indices of the valid sub-apertures (a circle of ``pupil_px`` diameter)
        in each face's pupil image; shape (faces, n)."""
        n, size = self.geometry.frame_px, self.geometry.pupil_px
        inside = self._valid_subapertures()
        index = np.arange(n * n).reshape(n, n)
        return np.array(
            [index[y0 : y0 + size, x0 : x0 + size][inside] for y0, x0 in self.geometry.origins()]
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
        size = self.geometry.pupil_px
        half = (size - 1) / 2
        y, x = np.mgrid[:size, :size]
        return np.hypot(x - half, y - half) <= size / 2

    def _pupil_intensities(self, image: np.ndarray) -> np.ndarray:
        """The intensities of the valid sub-apertures in each face's pupil image, (faces, n)."""
        return np.asarray(image)[self.subapertures]

    def raw_slopes(self, image: np.ndarray, rng: np.random.Generator | None = None):
        """Normalised x and y slopes of the valid sub-apertures (before reference subtraction).

        With ``rng``, the intensities are first read by the detector for the configured photons
        per frame (`psisim.wavefront_sensing.detector`: photon noise, and with a detector its own
        noise and the background; drawn only for the pixels the slopes use).
        """
        intensities = self._pupil_intensities(image)
        if rng is not None:
            intensities = self.detector.read(intensities * self.photons_per_frame, rng)
        total = np.mean(intensities.sum(axis=0))
        if total <= 0:
            return np.zeros(self.measurements)
        return (self.weights @ intensities).ravel() / total

    def slopes_derivative(self, image: np.ndarray, changes: np.ndarray) -> np.ndarray:
        """First-order change of `raw_slopes` (noiseless) at ``image`` for changes of the image,
        shape (B, pixels) -> (slopes, B): the quotient rule on s = (weights . I) / <sum I>."""
        intensities = self._pupil_intensities(image)
        total = np.mean(intensities.sum(axis=0))
        difference = np.moveaxis(np.asarray(changes)[:, self.subapertures], 0, -1)  # (faces, n, B)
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


class PyramidSensor:
    """The pyramid as the loop reads it: its optics' frame of the wavefront, then its
    estimator's slopes (``"pyramid"``) and their two means (``"pyramid_means"``, the tip/tilt
    it sees), read with the detector's noise when given a generator.

    Parameters
    ----------
    optics : PyramidOptics or psisim.wavefront_sensing.fast_pyramid.FastPyramid
        Anything with ``frames(wavefronts)``.
    estimator : PyramidEstimator
    """

    outputs = ("pyramid", "pyramid_means")

    def __init__(self, optics, estimator: PyramidEstimator):
        self.optics, self.estimator = optics, estimator

    def measure(self, wavefront: np.ndarray, rng: np.random.Generator | None) -> dict:
        """The measurements of a residual wavefront [m]."""
        image = self.optics.frames(wavefront[None, :])[0]
        measurements = self.estimator.slopes_and_means(image, rng)
        slopes = self.estimator.measurements
        return {"pyramid": measurements[:slopes], "pyramid_means": measurements[slopes:]}
