"""The science camera in the fast engine: the PSF and the vortex coronagraph's image with FFT
propagation in complex64, HCIPy's own multi-scale vortex masks in between."""

from __future__ import annotations

import hcipy
import numpy as np

from psisim.compute.backend import Backend
from psisim.optics.fraunhofer import FraunhoferFFT
from psisim.optics.pupil_field import PupilField
from psisim.optics.science_camera import ScienceCamera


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
        self.size, self._shape = coarse.shape[0], tuple(pupil_grid.shape)
        start = self.size // 2 - self._shape[0] // 2
        self._cut = slice(start, start + self._shape[0])
        self._transfer = xp.asarray(
            np.fft.ifftshift(np.asarray(masks[0]).reshape(coarse.shape)), dtype=np.complex64
        )
        self._padded = xp.zeros((self.size, self.size), dtype=np.complex64)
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

    def __init__(
        self, optics, pupil_grid, aperture, lyot_stop, backend: Backend, field: PupilField
    ):
        super().__init__(optics, pupil_grid, aperture, lyot_stop)
        self.backend, self.field = backend, field
        self.to_image = FraunhoferFFT(pupil_grid, self.focal_grid, optics.wavelength, backend)
        self._lyot = backend.xp.asarray(
            np.asarray(self.lyot_stop.apodization).reshape(pupil_grid.shape), np.complex64
        )
        self.vortex = FastVortex(self.coronagraph, pupil_grid, backend)
        self._shape = pupil_grid.shape
        # HCIPy's ``power``, which the peak was measured in, is the intensity times the pixel area.
        self._pixel_area = float(np.mean(self.focal_grid.weights))
        self._science_opd = self._science_cache = None  # see _science_field

    def _intensity(self, field):
        image = self.to_image(field.reshape(self._shape))
        power = (image.real**2 + image.imag**2).ravel() * self._pixel_area
        return self.backend.to_numpy(power) / self._peak

    def _science_field(self, opd):
        """The science-wavelength pupil field, computed once for the PSF and the coronagraph."""
        if self._science_opd is not opd:
            self._science_opd = opd
            self._science_cache = self.field.fields(opd[None], self.optics.wavelength)[0]
        return self._science_cache

    def psf_of_field(self, field) -> np.ndarray:
        return self._intensity(field)

    def coronagraphic_of_field(self, field) -> np.ndarray:
        return self._intensity(self.vortex(field.reshape(self._shape)) * self._lyot)

    def psf(self, opd):
        return self.psf_of_field(self._science_field(opd))

    def coronagraphic(self, opd):
        return self.coronagraphic_of_field(self._science_field(opd))
