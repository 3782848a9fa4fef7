"""The fast engine: the same physics as the reference, computed with FFTs in complex64 on one
array module (NumPy with ducc0's FFTs and numba's fused kernels, or CuPy on a GPU).

- Pyramid: HCIPy's shifted-pyramid modulation (`fast_modulation_method=True`): one pruned
  Fraunhofer transform of the pupil field to the focal plane, then the modulation positions as
  separable passes of 1-D FFTs against the factors of HCIPy's own shifted masks (`FastPyramid`),
  on the detector rows and columns of the four pupil images only. The shifted-mask image differs
  from the reference's default tilted-input image by the few per cent the finite focal field
  causes.
- Science camera: the PSF and the Lyot-plane-to-image propagation as pruned FFTs; the charge-2
  vortex is HCIPy's own multi-scale implementation, its coarse level a pruned FFT filter.
- DM: the same sparse influence functions; atmosphere: the same layers and the same order-5
  spline shift, as a separable filter on spline coefficients kept between whole-pixel moves
  (`psisim.atmosphere.CachedSplineAtmosphere`).
- Reconstructor: float16 storage with float32 sums, or float32 (`psisim.reconstructor`).
- Calibration: the Jacobian of the slopes, one linearised frame per actuator and a quarter of
  them by the mirror symmetry (`psisim.symmetry`), or push-pull pokes, several per batch (each
  poke its own frame, so exact); the Tikhonov inverse through the normal equations in float64
  blocks (`psisim.calibration.tikhonov_inverse`): no SVD, no dense U.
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
from psisim.reconstructor import loop_reconstructor
from psisim.science_camera import ScienceCamera
from psisim.symmetry import MirrorSymmetry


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


def separable_factors(masks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Column and row factors of masks that are outer products, shape (K, M, M) ->
    (K, M) and (K, M) with masks[k] = outer(columns[k], rows[k]).

    HCIPy's shifted pyramids are: the 4-sided pyramid's surface is (|x - x_k| + |y - y_k|)
    times a constant, even supersampled (a pixel average of a sum of a function of x and one of
    y), so its phase factor is a function of y times a function of x. Checked, not assumed.
    """
    masks = np.asarray(masks, np.complex128)
    y0, x0 = np.unravel_index(np.argmax(np.abs(masks[0])), masks[0].shape)
    rows = masks[:, y0, :] / masks[:, y0, x0][:, None]  # r(x0) = 1: equal shifts, equal rows
    columns = masks[:, :, x0]
    error = np.max(np.abs(masks - columns[:, :, None] * rows[:, None, :]))
    if error > 1e-9 * np.max(np.abs(masks)):
        raise ValueError(f"masks are not separable (outer-product error {error:.2e})")
    return columns, rows


class FastPyramid(PyramidWFS):
    """The modulated pyramid, HCIPy's shifted-mask method, as separable passes of 1-D FFTs.

    Each modulation position k multiplies the focal field (times the field stop and the two
    transforms' phase ramps, common to all k) by its shifted pyramid, c_k(y) r_k(x). The 2-D
    transform to the detector is done as row transforms, which only need r_k: positions with
    the same x shift share them (13 for 24 positions on a circle), then column transforms of
    each position, times c_k(y), on the detector columns kept only. |E|^2 is summed over the
    positions on the detector rows kept. ``detector_region`` = ``pupils`` keeps the rows and
    columns of the four pupil images (all that the slopes read; the rest of the frame is zero),
    ``all`` the whole frame. The frames equal the 2-D shifted-mask transforms to float32
    round-off (tested).

    `linear_image_of_fields` gives the first-order change of the frame for a change of the
    pupil field around the field of `set_linearisation_point`, for the Jacobian calibration.
    """

    #: Lines each compiled task transforms at once in the row pass and in the column pass
    #: (`psisim.kernels.row_pass`, `column_pass`): PSI-Red's fastest here (BENCHMARKS.md).
    row_block, column_block = 128, 32

    def __init__(self, config, pupil_grid, backend: Backend, detector_region: str = "pupils"):
        super().__init__(config, pupil_grid, fast_modulation_method=True)
        self.backend = backend
        xp = backend.xp
        sensor = self.optics.pyramid_wavefront_sensor
        focal_grid, wavelength = sensor.focal_grid, config.wfs_wavelength
        unit = hcipy.Wavefront(
            hcipy.Field(np.ones(focal_grid.size, complex), focal_grid), wavelength
        )
        spatial_filter = np.asarray(sensor.spatial_filter.forward(unit).electric_field)
        self.to_focal = FraunhoferFFT(pupil_grid, focal_grid, wavelength, backend)
        to_detector = FraunhoferFFT(focal_grid, self.output_grid, wavelength, backend)
        if to_detector.size != self.to_focal.size:
            raise AssertionError("focal and detector transforms must share their FFT size")
        size = self.to_focal.size
        ramps = backend.to_numpy(self.to_focal.output_ramp) * backend.to_numpy(
            to_detector.input_ramp
        )
        self._common = xp.asarray(spatial_filter.reshape(size, size) * ramps, np.complex64)
        # HCIPy keeps the shifted pyramids of its fast method in this (private) list.
        pyramids = np.array(
            [
                np.asarray(a.forward(unit).electric_field).reshape(size, size)
                for a in self.optics._pyramid_apodizers
            ]
        )
        columns, rows = separable_factors(pyramids)
        distinct, groups = _distinct_rows(rows)
        order = np.argsort(groups, kind="stable")  # positions sharing row transforms together
        self._groups = groups[order]
        self._row_factors = xp.asarray(distinct, np.complex64)
        self._column_factors = xp.asarray(columns[order], np.complex64)
        gain = abs(complex(backend.to_numpy(to_detector.output_ramp)[0, 0])) ** 2
        pixel_area = float(np.mean(self.output_grid.weights))
        self._scale = gain * pixel_area / len(pyramids)
        self._set_region(detector_region)
        self._linearisation = None

    def _set_region(self, region: str) -> None:
        """The detector rows and columns computed, as bands of equal length (at the optics'
        sampling): the four pupil images' (``pupils``) or the whole frame (``all``)."""
        b, n = self.config.optics_oversampling, self.output_grid.shape[0]
        if region == "pupils":
            origins = np.array(self.pupil_origins())
            self._row_starts, column_starts = (b * np.unique(origins[:, axis]) for axis in (0, 1))
            self._band = b * self.config.pupil_px
        elif region == "all":
            self._row_starts = column_starts = np.array([0])
            self._band = n
        else:
            raise ValueError(f"unknown detector region {region!r}")
        self._rows, self._columns = (
            np.concatenate([np.arange(first, first + self._band) for first in starts])
            for starts in (self._row_starts, column_starts)
        )
        detector = n // b
        rows, columns = self._rows[::b] // b, self._columns[::b] // b
        self._frame_index = (rows[:, None] * detector + columns[None, :]).ravel()
        self._detector_pixels = detector**2

    def _modulation_passes(self, fields, mode: str, reference=None):
        """The frames of pupil fields (B, N, N) as the row pass then the column pass; ``mode``
        (`psisim.kernels.column_pass`): ``power`` the frames, ``linear`` their first-order change
        around the detector fields ``reference``, ``keep`` those fields into ``reference``."""
        xp = self.backend.xp
        batch = len(fields)
        focal = self.to_focal.transform_padded(fields)
        xp.multiply(focal, self._common, out=focal)
        rows = self._row_pass(focal)
        power = xp.zeros((batch, self._columns.size, self._rows.size), np.float32)
        if reference is None:
            reference = xp.empty((len(self._groups), self._columns.size, 0), np.complex64)
        self._column_pass(rows, mode, reference, power)
        binned = bin_to_detector(
            xp.swapaxes(power, 1, 2).reshape(batch, -1).astype(np.float64) * self._scale,
            self.config.optics_oversampling,
            xp,
            shape=(self._rows.size, self._columns.size),
        )
        frames = xp.zeros((batch, self._detector_pixels))
        frames[:, self._frame_index] = binned
        return frames

    def _row_pass(self, focal):
        """The focal fields (B, M, M) times each distinct row factor, transformed along x, on
        the kept columns: (B, row factors, columns kept, M)."""
        xp = self.backend.xp
        shape = (len(focal), len(self._row_factors), self._columns.size, focal.shape[-1])
        if self.backend.kernels:
            from psisim import kernels

            rows = xp.empty(shape, np.complex64)
            kernels.row_pass(focal, self._row_factors, self._columns, self.row_block, rows)
            return rows
        rows = focal[:, None] * self._row_factors[None, :, None, :]
        self.backend.fft_in_place(rows, axis=3)
        return xp.ascontiguousarray(xp.swapaxes(rows[..., self._columns], 2, 3))

    def _column_pass(self, rows, mode: str, reference, power) -> None:
        """Each position's row transforms times its column factor, transformed along y, read on
        the kept rows as ``mode`` says (`_modulation_passes`)."""
        if self.backend.kernels:
            from psisim import kernels

            code = {"power": kernels.POWER, "linear": kernels.LINEAR, "keep": kernels.KEEP}[mode]
            kernels.column_pass(
                rows,
                self._groups,
                self._column_factors,
                self._row_starts,
                self._band,
                self.column_block,
                code,
                reference,
                power,
            )
            return
        fields = rows[:, self._groups] * self._column_factors[None, :, None, :]
        kept = self.backend.fft_in_place(fields, axis=3)[..., self._rows]
        if mode == "power":
            power += (kept.real**2 + kept.imag**2).sum(axis=1)
        elif mode == "linear":
            power += 2 * (reference.real * kept.real + reference.imag * kept.imag).sum(axis=1)
        else:
            reference[...] = kept[0]

    def image_of_fields(self, fields):
        """Noiseless frames of pupil fields, shape (B, N, N) -> (B, pixels), on the backend."""
        return self._modulation_passes(fields, "power")

    def set_linearisation_point(self, field) -> None:
        """Keep the detector fields of each modulation position for a pupil field (N, N), on
        the kept rows and columns, for `linear_image_of_fields`."""
        shape = (len(self._groups), self._columns.size, self._rows.size)
        self._linearisation = self.backend.xp.empty(shape, np.complex64)
        self._modulation_passes(field[None], "keep", self._linearisation)

    def linear_image_of_fields(self, changes):
        """First-order change of the frames for changes dE of the pupil field around the field
        of `set_linearisation_point`, shape (B, N, N) -> (B, pixels): the modulation sum of
        2 Re(conj(E_k) dE_k), with E_k and dE_k the detector fields of position k."""
        return self._modulation_passes(changes, "linear", self._linearisation)


def _positions_in(order: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """For each of ``indices``, its position in ``order`` (the same set of values)."""
    where = {int(value): position for position, value in enumerate(order)}
    return np.array([where[int(value)] for value in indices])


def _distinct_rows(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct row factors (to 1e-9) and, for each position, the index of its own."""
    distinct, groups = [], []
    for row in rows:
        match = next((g for g, d in enumerate(distinct) if np.max(np.abs(d - row)) < 1e-9), None)
        if match is None:
            distinct.append(row)
            match = len(distinct) - 1
        groups.append(match)
    return np.array(distinct), np.array(groups)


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
        self._padded = xp.zeros((self._size, self._size), dtype=np.complex64)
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
        xp, backend, cut = self.backend.xp, self.backend, self._cut
        padded = self._padded
        padded[...] = 0
        padded[cut, cut] = field
        # The coarse filter as pruned FFTs: along x over the N non-zero rows only, along y over
        # all; back along y over all, then along x over the N rows kept only.
        backend.fft_in_place(padded[cut], axis=1)
        backend.fft_in_place(padded, axis=0)
        xp.multiply(padded, self._transfer, out=padded)
        backend.ifft_in_place(padded, axis=0)
        lyot = backend.ifft_in_place(padded[cut], axis=1)[:, cut].copy()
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

    @property
    def interaction_method(self) -> str:
        return self.config.interaction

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
        (`PyramidWFS.slopes_derivative`). With the system's mirror symmetry, each orbit's
        first actuator's frame gives the others' mirrored (`psisim.symmetry`)."""
        if self.config.interaction != "jacobian":
            return super().interaction_columns(indices)
        if self._symmetry is None:
            frames = self._linear_frames(indices)
        else:
            order, frames = self._symmetry.expand(indices, self._linear_frames)
            frames = frames[_positions_in(order, indices)]
        return self.wfs.slopes_derivative(self._flat_frame, frames)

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
