"""Frozen-flow turbulence: HCIPy infinite phase screens, one per layer.

Each layer is an `hcipy.InfiniteAtmosphericLayer` (Assemat et al. 2006 extrusion, von Karman
statistics with outer scale L0) carrying its share of the Cn^2 that gives the scenario's r0 at
500 nm, moving with its wind. Each layer draws from its own seeded generator. Tip and tilt are
projected out over the pupil when the scenario says so, as in the paper.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import hcipy
import numpy as np

from psisim.optics.pupil_modes import remove_modes


@dataclass(frozen=True)
class Turbulence:
    """The turbulence the layers are drawn from.

    Parameters
    ----------
    r0 : float
        Fried parameter at 500 nm [m].
    outer_scale : float
        von Karman outer scale [m].
    layers : tuple of (fraction, vx, vy)
        Each layer's share of Cn^2 and wind [m/s].
    tip_tilt_removed : bool
        Whether the turbulence's tip and tilt (and piston) are taken out of every frame.
    """

    r0: float
    outer_scale: float
    layers: tuple
    tip_tilt_removed: bool

    @classmethod
    def of(cls, config) -> Turbulence:
        return cls(config.r0, config.outer_scale, config.layers, config.tip_tilt_removed)


class Atmosphere:
    """The turbulent layers above the telescope, HCIPy's infinite frozen-flow layers.

    Parameters
    ----------
    turbulence : Turbulence
    grid : hcipy.Grid
        The pupil grid.
    seeds : list of numpy.random.SeedSequence
        One per layer.
    modes : psisim.optics.pupil_modes.PupilModes, optional
        Piston, tip and tilt over the aperture, removed when ``tip_tilt_removed``.
    """

    interpolation = True  # HCIPy's order-5 spline for sub-pixel shifts

    def __init__(self, turbulence: Turbulence, grid, seeds, modes=None):
        if turbulence.tip_tilt_removed and modes is None:
            raise ValueError("removing the tip/tilt needs the pupil's modes")
        cn2 = hcipy.Cn_squared_from_fried_parameter(turbulence.r0, 500e-9)
        self.layers = [
            hcipy.InfiniteAtmosphericLayer(
                grid,
                fraction * cn2,
                turbulence.outer_scale,
                np.array([vx, vy]),
                use_interpolation=self.interpolation,
                seed=np.random.default_rng(seed),
            )
            for (fraction, vx, vy), seed in zip(turbulence.layers, seeds, strict=True)
        ]
        self.tip_tilt_removed = turbulence.tip_tilt_removed
        self._modes = modes

    def evolve_until(self, time: float) -> None:
        for layer in self.layers:
            layer.t = time

    def _layer_phase(self, layer, wavelength: float) -> np.ndarray:
        return np.asarray(layer.phase_for(wavelength))

    def wavefront(self, time: float) -> np.ndarray:
        """The turbulence at ``time`` as a wavefront error [m] (the phase at 1 m is 2 pi OPD)."""
        self.evolve_until(time)
        return self.phase(1.0) / (2 * np.pi)

    def skip(self, times, until: float) -> None:
        """Move to ``until`` without evaluating the phase (frozen flow: the layers only move)."""
        self.evolve_until(until)

    def phase(self, wavelength: float) -> np.ndarray:
        """Total phase of the layers at ``wavelength`` [rad], tip and tilt removed if asked."""
        phase = sum(self._layer_phase(layer, wavelength) for layer in self.layers)
        if self.tip_tilt_removed:
            phase = remove_modes(phase, self._modes.basis, self._modes.weights)
        return phase

    def state(self) -> list:
        """Everything needed to continue the layers exactly (for checkpoints)."""
        return self.layers

    def restore(self, state) -> None:
        self.layers = state


def bspline5_weights(fraction: float) -> np.ndarray:
    """Weights of the six spline coefficients k = -2..3 around a sample at ``fraction`` in
    [0, 1) past a whole pixel: the centred quintic B-spline beta5(fraction - k).

    beta5(x) = (1/120) sum_{j=0}^{6} (-1)^j C(6, j) max(0, x + 3 - j)^5 (Unser 1999, "Splines:
    a perfect fit for signal and image processing", eq. 4); they sum to 1.
    """
    x = fraction - np.arange(-2, 4)
    total = np.zeros(6)
    for j in range(7):
        total += (-1) ** j * math.comb(6, j) * np.maximum(0.0, x + 3 - j) ** 5
    return total / 120


class CachedSplineAtmosphere(Atmosphere):
    """The same layers and the same order-5 spline sub-pixel shift as HCIPy, evaluated as a
    separable 6-tap filter on spline coefficients kept between whole-pixel moves.

    HCIPy shifts each layer with ``scipy.ndimage.affine_transform(screen, [1, 1], offset,
    mode='nearest', order=5)``, which pads the screen by 12 pixels (edge values), spline-filters it
    and evaluates the spline at every pixel plus the offset. The filtering only changes when the
    layer moves by a whole pixel (every 10 steps for PSI-Red at 10 m/s): it is kept. The offset is
    the same for every pixel, so the evaluation is a separable filter: six quintic B-spline
    weights (`bspline5_weights`) along y, then six along x, on the coefficients around each
    pixel. The result is HCIPy's to round-off (tested over extrusions).
    """

    interpolation = False
    _PAD = 12  # scipy's pre-padding for mode='nearest'

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._coefficients = {}

    def _layer_phase(self, layer, wavelength: float) -> np.ndarray:
        from scipy import ndimage

        grid = layer.input_grid
        # The one private attribute read of HCIPy: the layer's whole-pixel screen, which its
        # public ``phase_for`` only gives shifted by the spline; no public piece holds it
        # (pinned: tests/psisim/engines/test_fast_numerics.py checks HCIPy's phase to
        # round-off over extrusions, and fails if the attribute goes).
        screen = layer._achromatic_screen
        cached = self._coefficients.get(id(layer))
        if cached is None or cached[0] is not screen:
            padded = np.pad(np.asarray(screen).reshape(grid.shape), self._PAD, mode="edge")
            cached = (screen, ndimage.spline_filter(padded, 5, mode="nearest"))
            self._coefficients[id(layer)] = cached
        pixel_centre = np.round(layer.center / grid.delta)
        offset = ((layer.center - pixel_centre * grid.delta) / grid.delta)[::-1] + self._PAD
        rows, columns = grid.shape
        shifted = cached[1]
        for axis, (length, shift) in enumerate(zip((rows, columns), offset, strict=True)):
            whole = math.floor(shift)
            weights = bspline5_weights(shift - whole)
            first = whole - 2  # the six coefficients around sample i: i + whole - 2 .. + 3
            window = [slice(None), slice(None)]
            filtered = None
            for k, weight in enumerate(weights):
                window[axis] = slice(first + k, first + k + length)
                tap = weight * shifted[tuple(window)]
                filtered = tap if filtered is None else filtered + tap
            shifted = filtered
        return shifted.ravel() / wavelength

    def restore(self, state) -> None:
        super().restore(state)
        self._coefficients = {}
