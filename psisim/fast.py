"""The fast engine: the same physics as the reference, computed with FFTs in complex64 on one
array module (NumPy, or CuPy on a GPU).

- Pyramid: HCIPy's shifted-pyramid modulation (`fast_modulation_method=True`): one Fraunhofer
  transform of the pupil field to the focal plane, then the modulation positions as one batched
  FFT against precomputed masks (spatial filter x shifted pyramid x the transforms' phase ramps,
  taken from HCIPy's own optics so the physics is identical). The shifted-mask image differs from
  the reference's default tilted-input image by the 1-2% the finite focal field causes.
- Science camera: the PSF and the Lyot-plane-to-image propagation as FFTs; the charge-2 vortex is
  HCIPy's own multi-scale implementation.
- DM: the same sparse influence functions; atmosphere: the same layers and the same order-5
  spline shift, its spline filter kept between whole-pixel moves
  (`psisim.atmosphere.CachedSplineAtmosphere`).
- Calibration: push-pull pokes, several per batched FFT (each poke its own frame, so exact), and
  the Tikhonov inverse through the normal equations in float64 blocks
  (`psisim.calibration.tikhonov_inverse`): no SVD, no dense U.
"""

from __future__ import annotations

import math

import hcipy
import numpy as np

from psisim.atmosphere import CachedSplineAtmosphere
from psisim.backend import Backend, make_backend
from psisim.calibration import tikhonov_inverse
from psisim.config import SimulationConfig
from psisim.engine import Engine
from psisim.fraunhofer import FraunhoferFFT
from psisim.pyramid import PyramidWFS, bin_to_detector
from psisim.science_camera import ScienceCamera


def estimate_memory_bytes(config: SimulationConfig, batch: int = 4) -> int:
    """Peak memory of the fast engine, calibration included: the float32 interaction matrix,
    the float64 normal matrix, the float32 reconstructor, and the batched pyramid arrays."""
    slopes, actuators = config.matrix_shape_estimate
    matrices = 4 * slopes * actuators * 2 + 8 * actuators**2 + 8 * 4096 * actuators * 2
    focal = (3 * config.optics_px) ** 2
    pyramid = 8 * focal * config.modulation_steps * (2 * batch + 1) * 2
    return int(matrices + pyramid + 512 * 1024**2)


class FastPyramid(PyramidWFS):
    """The modulated pyramid as one forward and one batched FFT (see the module docstring)."""

    def __init__(self, config, pupil_grid, backend: Backend):
        super().__init__(config, pupil_grid, fast_modulation_method=True)
        self.backend = backend
        xp = backend.xp
        sensor = self.optics.pyramid_wavefront_sensor
        focal_grid, wavelength = sensor.focal_grid, config.wfs_wavelength
        unit = hcipy.Wavefront(
            hcipy.Field(np.ones(focal_grid.size, complex), focal_grid), wavelength
        )
        spatial_filter = np.asarray(sensor.spatial_filter.forward(unit).electric_field)
        # HCIPy keeps the shifted pyramids of its fast method in this (private) list.
        pyramids = [
            np.asarray(a.forward(unit).electric_field) for a in self.optics._pyramid_apodizers
        ]
        self.to_focal = FraunhoferFFT(pupil_grid, focal_grid, wavelength, backend)
        to_detector = FraunhoferFFT(focal_grid, self.output_grid, wavelength, backend)
        if to_detector.size != self.to_focal.size:
            raise AssertionError("focal and detector transforms must share their FFT size")
        size = self.to_focal.size
        ramps = backend.to_numpy(self.to_focal.output_ramp) * backend.to_numpy(
            to_detector.input_ramp
        )
        masks = np.array([(p * spatial_filter).reshape(size, size) for p in pyramids]) * ramps
        self.masks = xp.asarray(masks, dtype=np.complex64)
        gain = abs(complex(backend.to_numpy(to_detector.output_ramp)[0, 0])) ** 2
        pixel_area = float(np.mean(self.output_grid.weights))
        self._scale = gain * pixel_area / len(pyramids)
        self._detector = self.output_grid.shape[0]
        self._buffers = {}

    def image_of_fields(self, fields):
        """Noiseless frames of pupil fields, shape (B, N, N) -> (B, pixels), on the backend."""
        xp, n = self.backend.xp, self._detector
        focal = self.to_focal.transform_padded(fields)
        buffer = self._buffers.get(len(fields))
        if buffer is None:  # one work array per batch size, reused every frame
            buffer = xp.empty((len(fields), *self.masks.shape), dtype=np.complex64)
            self._buffers[len(fields)] = buffer
        xp.multiply(focal[:, None, :, :], self.masks[None], out=buffer)
        # The 2-D FFT as rows then columns, the columns only for the n x n detector kept.
        self.backend.fft_in_place(buffer, axis=3)
        self.backend.fft_in_place(buffer[..., :n], axis=2)
        # |E|^2 summed over the modulation: square the (real, imaginary) pairs in place.
        pairs = buffer.view(np.float32)[:, :, :n, : 2 * n]
        xp.square(pairs, out=pairs)
        summed = pairs.sum(axis=1)  # over the modulation
        power = summed[..., 0::2] + summed[..., 1::2]
        power = (power * self._scale).reshape(len(fields), n * n).astype(xp.float64)
        return bin_to_detector(power, self.config.optics_oversampling, xp)


class FastVortex:
    """HCIPy's multi-scale charge-2 vortex (`hcipy.VortexCoronagraph`) with its own masks, in
    complex64: the coarsest level as a zero-padded FFT filter, the finer levels as small matrix
    Fourier transforms on windows around the singularity (HCIPy's `MultiScaleCoronagraph`),
    summed into the Lyot-plane field.
    """

    def __init__(self, vortex: hcipy.VortexCoronagraph, pupil_grid, backend: Backend):
        xp = backend.xp
        self.backend = backend
        masks = vortex.focal_masks
        coarse = masks[0].grid
        self._size, self._shape = coarse.shape[0], tuple(pupil_grid.shape)
        start = self._size // 2 - self._shape[0] // 2
        self._cut = slice(start, start + self._shape[0])
        self._transfer = xp.asarray(
            np.fft.ifftshift(np.asarray(masks[0]).reshape(coarse.shape)), dtype=np.complex64
        )
        x = np.unique(np.asarray(pupil_grid.x))
        dx = float(pupil_grid.delta[0])
        self._levels = []
        for mask in masks[1:]:
            u = np.unique(np.asarray(mask.grid.x))
            du = float(mask.grid.delta[0])
            forward = np.exp(-2j * np.pi * np.outer(u, x)) * dx
            backward = np.exp(2j * np.pi * np.outer(x, u)) * du
            self._levels.append(
                tuple(
                    xp.asarray(a, dtype=np.complex64)
                    for a in (forward, np.asarray(mask).reshape(mask.grid.shape), backward)
                )
            )

    def __call__(self, field):
        """Lyot-plane field for a pupil field of shape (N, N)."""
        xp, backend = self.backend.xp, self.backend
        padded = xp.zeros((self._size, self._size), dtype=np.complex64)
        padded[self._cut, self._cut] = field
        lyot = backend.ifft2(backend.fft2(padded) * self._transfer)[self._cut, self._cut]
        for forward, mask, backward in self._levels:
            focal = (forward @ field @ forward.T) * mask
            lyot = lyot + backward @ focal @ backward.T
        return lyot


class FastScienceCamera(ScienceCamera):
    """PSF and coronagraphic images with FFT propagation (HCIPy's vortex in between)."""

    def __init__(self, config, pupil_grid, aperture, backend: Backend):
        super().__init__(config, pupil_grid, aperture)
        self.backend = backend
        self.to_image = FraunhoferFFT(
            pupil_grid, self.focal_grid, config.science_wavelength, backend
        )
        self._lyot = backend.xp.asarray(
            np.asarray(self.lyot_stop.apodization).reshape(pupil_grid.shape), np.complex64
        )
        self.vortex = FastVortex(self.coronagraph, pupil_grid, backend)
        self._pupil_grid = pupil_grid
        self._shape = pupil_grid.shape
        # HCIPy's ``power``, which the peak was measured in, is the intensity times the pixel area.
        self._pixel_area = float(np.mean(self.focal_grid.weights))

    def _intensity(self, field):
        image = self.to_image(field.reshape(self._shape))
        power = (image.real**2 + image.imag**2).ravel() * self._pixel_area
        return self.backend.to_numpy(power) / self._peak

    def psf_of_field(self, field) -> np.ndarray:
        return self._intensity(field)

    def coronagraphic_of_field(self, field) -> np.ndarray:
        return self._intensity(self.vortex(field.reshape(self._shape)) * self._lyot)


class FastEngine(Engine):
    """The closed loop with FFT optics in complex64 (see the module docstring)."""

    name = "fast"
    estimate_memory_bytes = staticmethod(estimate_memory_bytes)
    calibration_batch = 4
    inverse = staticmethod(tikhonov_inverse)

    reconstructor_dtype = np.float32

    def __init__(
        self, config, store, progress=None, calibrated=True, backend: Backend | None = None
    ):
        self.backend = backend or make_backend("cpu")
        super().__init__(config, store, progress, calibrated)

    def _build_optics(self) -> None:
        xp = self.backend.xp
        self.wfs = FastPyramid(self.config, self.pupil_grid, self.backend)
        self.camera = FastScienceCamera(self.config, self.pupil_grid, self.aperture, self.backend)
        aperture = np.asarray(self.aperture, dtype=float)
        amplitude = aperture / math.sqrt(float(np.sum(aperture**2 * self.pupil_grid.weights)))
        self._amplitude = xp.asarray(amplitude, dtype=np.float32)
        self._influence = self.influence.astype(np.float32)
        self._science_opd = self._science_cache = None  # see _science_field

    def _make_atmosphere(self, seeds):
        return CachedSplineAtmosphere(
            self.config, self.pupil_grid, self._modes, self._weights, seeds
        )

    def surface(self, actuators):
        return self._influence @ np.asarray(actuators, np.float32)

    def calibration_frames(self, actuators):
        surfaces = (self._influence @ np.asarray(actuators, np.float32).T).T
        return self.frames(2 * surfaces)

    def _fields(self, opd, wavelength: float):
        """Unit-power pupil fields (B, N, N) for wavefront errors (B, px) [m]."""
        xp = self.backend.xp
        phase = xp.asarray(opd, dtype=np.float32) * np.float32(2 * np.pi / wavelength)
        fields = self._amplitude * (xp.cos(phase) + 1j * xp.sin(phase))
        return fields.reshape(len(fields), *self.pupil_grid.shape)

    def frames(self, opd):
        fields = self._fields(opd, self.config.wfs_wavelength)
        return self.backend.to_numpy(self.wfs.image_of_fields(fields))

    def _science_field(self, opd):
        """The science-wavelength pupil field, computed once for the PSF and the coronagraph."""
        if self._science_opd is not opd:
            self._science_opd = opd
            self._science_cache = self._fields(opd[None], self.config.science_wavelength)[0]
        return self._science_cache

    def psf(self, opd):
        return self.camera.psf_of_field(self._science_field(opd))

    def coronagraphic(self, opd):
        return self.camera.coronagraphic_of_field(self._science_field(opd))
