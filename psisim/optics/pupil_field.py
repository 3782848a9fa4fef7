"""The pupil's electric field for a wavefront error: unit power over the aperture, the phase
2 pi OPD / lambda, as HCIPy wavefronts (`wavefront_of`, complex128) or as complex64 arrays on an
array module (`PupilField`, the fast engine's)."""

from __future__ import annotations

import math

import hcipy
import numpy as np

from psisim.compute.backend import Backend


def wavefront_of(aperture, grid, opd: np.ndarray, wavelength: float) -> hcipy.Wavefront:
    """The unit-power HCIPy wavefront of a pupil wavefront error ``opd`` [m] at ``wavelength``."""
    field = aperture * np.exp(2j * np.pi / wavelength * opd)
    wavefront = hcipy.Wavefront(hcipy.Field(field, grid), wavelength)
    wavefront.total_power = 1
    return wavefront


class PupilField:
    """Unit-power pupil fields in complex64 on a backend's array module."""

    def __init__(self, aperture, grid, backend: Backend):
        aperture = np.asarray(aperture, dtype=float)
        amplitude = aperture / math.sqrt(float(np.sum(aperture**2 * grid.weights)))
        self.backend = backend
        self.shape = tuple(grid.shape)
        #: The field's amplitude on the pupil grid (flat), float32 on the backend.
        self.amplitude = backend.xp.asarray(amplitude, dtype=np.float32)

    def fields(self, opd, wavelength: float):
        """Fields (B, N, N) for wavefront errors (B, pixels) [m]."""
        xp = self.backend.xp
        phase = xp.asarray(opd, dtype=np.float32) * np.float32(2 * np.pi / wavelength)
        fields = self.amplitude * (xp.cos(phase) + 1j * xp.sin(phase))
        return fields.reshape(len(fields), *self.shape)

    def flat(self):
        """The field of a flat wavefront (N, N), complex64."""
        return self.amplitude.reshape(self.shape).astype(np.complex64)
