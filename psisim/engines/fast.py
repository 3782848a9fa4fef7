"""The fast engine: the same physics as the reference, computed with FFTs in complex64 on one
array module (NumPy with ducc0's FFTs and numba's fused kernels, or CuPy on a GPU).

- Pyramid: HCIPy's shifted-pyramid modulation (`fast_modulation_method=True`): one pruned
  Fraunhofer transform of the pupil field to the focal plane, then the modulation positions as
  separable passes of 1-D FFTs against the factors of HCIPy's own shifted masks (the 3-sided
  pyramid's: whole 2-D transforms, pruned alike), on the detector rows and columns of the pupil
  images only (`psisim.wavefront_sensing.fast_pyramid.FastPyramid`). The shifted-mask image differs
  from the reference's default tilted-input image by the few per cent the finite focal field
  causes.
- Science camera: the PSF and the Lyot-plane-to-image propagation as pruned FFTs; the charge-2
  vortex is HCIPy's own multi-scale implementation, its coarse level a pruned FFT filter.
- DM: the same sparse influence functions; atmosphere: the same layers and the same order-5
  spline shift, as a separable filter on spline coefficients kept between whole-pixel moves
  (`psisim.disturbances.atmosphere.CachedSplineAtmosphere`).
- Reconstructor: float16 storage with float32 sums, or float32 (`psisim.control.reconstructor`).
- Calibration: the Jacobian of the slopes, one linearised frame per actuator and a quarter of
  them by the mirror symmetry (`psisim.control.symmetry`), or push-pull pokes, several per batch
  (each poke its own frame, so exact); the Tikhonov inverse through the normal equations in float64
  blocks (`psisim.control.calibration.tikhonov_inverse`): no SVD, no dense U.
"""

from __future__ import annotations

import math

import numpy as np

from psisim.compute.backend import Backend, make_backend
from psisim.config import SimulationConfig
from psisim.control.calibration import tikhonov_inverse
from psisim.control.reconstructor import loop_reconstructor
from psisim.control.symmetry import MirrorSymmetry
from psisim.disturbances.atmosphere import CachedSplineAtmosphere
from psisim.engines.engine import Engine
from psisim.optics.fast_science_camera import FastScienceCamera
from psisim.wavefront_sensing.fast_pyramid import FastPyramid


def estimate_memory_bytes(config: SimulationConfig, batch: int = 4) -> int:
    """Peak memory of the fast engine, calibration included: the float32 interaction matrix and
    reconstructor, the float64 normal matrix (twice, while it is made symmetric) and its row
    blocks, and the pyramid's work arrays (the focal fields, their row transforms on the kept
    columns, one per distinct x shift of the modulation, and the linearisation point's detector
    fields)."""
    slopes, actuators = config.matrix_shape_estimate
    matrices = 4 * slopes * actuators * 2 + 16 * actuators**2 + 8 * 4096 * actuators * 2
    focal = 3 * config.optics_px
    kept = 2 * config.pupil_px * config.optics_oversampling
    row_factors = config.modulation_steps // 2 + 1
    pyramid = 8 * batch * (focal**2 + row_factors * kept * focal + kept**2)
    pyramid += 8 * config.modulation_steps * kept**2
    return int(matrices + pyramid + 512 * 1024**2)


def _positions_in(order: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """For each of ``indices``, its position in ``order`` (the same set of values)."""
    where = {int(value): position for position, value in enumerate(order)}
    return np.array([where[int(value)] for value in indices])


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

    @property
    def interaction_method(self) -> str:
        return self.interaction_of(self.config)

    @classmethod
    def interaction_of(cls, config) -> str:
        return config.interaction

    def _build_optics(self) -> None:
        xp = self.backend.xp
        self.wfs = FastPyramid(self.config, self.pupil_grid, self.backend)
        self.camera = FastScienceCamera(self.config, self.pupil_grid, self.aperture, self.backend)
        aperture = np.asarray(self.aperture, dtype=float)
        amplitude = aperture / math.sqrt(float(np.sum(aperture**2 * self.pupil_grid.weights)))
        self._amplitude = xp.asarray(amplitude, dtype=np.float32)
        self._influence = self.influence.astype(np.float32)
        self._science_opd = self._science_cache = None  # see _science_field
        self._symmetry = None  # found when the Jacobian calibration needs it

    def loop_reconstructor(self, matrix):
        return loop_reconstructor(matrix, self.config.reconstructor_precision)

    def stepping(self):
        """One BLAS thread while the loop steps. The loop's only BLAS products are the vortex's
        small matrix Fourier transforms, which a second OpenBLAS thread does not speed up and,
        when anything else runs on the machine (a second run, a Dask worker), makes spin-wait:
        measured with a run beside it, Keck's vortex took 227 ms instead of 0.43 ms. The
        calibration's large products, before the loop, keep every thread."""
        from threadpoolctl import threadpool_limits

        return threadpool_limits(1, user_api="blas")

    # --- the Jacobian calibration --------------------------------------------------------------

    def _prepare_jacobian(self) -> None:
        """The linearisation point (a flat wavefront) and the mirror symmetry of the system."""
        flat = self._amplitude.reshape(self.pupil_grid.shape).astype(np.complex64)
        self.wfs.set_linearisation_point(flat)
        self._flat_frame = self.backend.to_numpy(self.wfs.image_of_fields(flat[None]))[0]
        detector = 2 * self.config.pupil_separation_px
        self._symmetry = MirrorSymmetry.of(
            tuple(self.pupil_grid.shape),
            self.aperture,
            self.influence,
            self._flat_frame,
            (detector, detector),
            self.config.pixels_per_actuator,
        )

    def calibration_batches(self):
        if self.config.interaction != "jacobian":
            return super().calibration_batches()
        self._prepare_jacobian()
        if self._symmetry is None:
            return super().calibration_batches()
        return self._symmetry.batches(self.calibration_batch)

    def interaction_columns(self, indices):
        """Columns by push-pull, or as the Jacobian of the slopes at a flat wavefront: the
        first-order change of the frame for each actuator's change of phase, (4 pi / lambda) x
        its influence function (the DM reflects), through the linearised pyramid
        (`FastPyramid.linear_image_of_fields`) and the quotient rule of the slopes
        (`PyramidEstimator.slopes_derivative`). With the system's mirror symmetry, each orbit's
        first actuator's frame gives the others' mirrored (`psisim.control.symmetry`)."""
        if self.config.interaction != "jacobian":
            return super().interaction_columns(indices)
        if self._symmetry is None:
            frames = self._linear_frames(indices)
        else:
            order, frames = self._symmetry.expand(indices, self._linear_frames)
            frames = frames[_positions_in(order, indices)]
        return self.estimator.slopes_derivative(self._flat_frame, frames)

    def _linear_frames(self, indices) -> np.ndarray:
        """First-order frame changes per metre of stroke of actuators, (len(indices), pixels)."""
        xp = self.backend.xp
        wavenumber = np.float32(4 * np.pi / self.config.wfs_wavelength)
        influence = xp.asarray(self._influence[:, indices].toarray().T)
        changes = (1j * wavenumber) * influence * self._amplitude
        changes = changes.reshape(len(indices), *self.pupil_grid.shape).astype(np.complex64)
        return self.backend.to_numpy(self.wfs.linear_image_of_fields(changes))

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
