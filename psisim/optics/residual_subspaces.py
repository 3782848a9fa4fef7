"""Where a residual wavefront lives: its RMS in named subspaces and regions of the pupil.

Per step, the loop's residual (piston removed, over the aperture's weights) is split into

- ``tip_tilt_nm``: its tip and tilt;
- ``petal_nm``: the petal modes, the piston of each pupil fragment the spiders cut (the angular
  sectors between the telescope's spider arms, `psisim.optics.pupils.pupil_fragments`; six for
  TMT and Keck), orthogonal to piston, tip and tilt (`psisim.optics.pupil_modes.petal_modes`:
  five modes). A pyramid sensor sees a fragment's piston only through the diffraction across
  the spider, so a loop can leave it (the island or petal effect of ELT-class pyramid systems:
  Bertrou-Cantou et al. 2022, A&A 658, A49; Engler et al. 2022, A&A 666, A144);
- ``segment_piston_nm``: the piston of each primary-mirror segment;
- ``low_order_nm``: Zernike radial orders 2-5 (Noll 4-21);
- five bands of spatial frequency [cycles per pupil] (`BANDS`): below 5, from 5 to half the
  DM's cut-off, from there to the cut-off (actuators across / 2), from the cut-off to the WFS's
  Nyquist frequency (pupil pixels across / 2: what the pyramid sees and the DM cannot make), and
  beyond it. By Parseval's theorem the bands' mean squares add up to the residual's;
- ``edge_nm`` and ``spider_nm``: the RMS over the pupil's outer ring one actuator pitch wide and
  over the pixels within one pitch of a spider arm (where weakly seen actuators run away).

The subspaces overlap (the petals are low spatial frequencies, the tip/tilt a low order): each is
a projection, not a share of an additive breakdown; only the bands add up.
"""

from __future__ import annotations

import math

import hcipy
import numpy as np
import scipy.sparse

from psisim.optics import pupils
from psisim.optics.pupil_modes import orthonormalised, petal_modes

#: The telemetry columns, in the order they are kept.
COLUMNS = (
    "tip_tilt_nm",
    "petal_nm",
    "segment_piston_nm",
    "low_order_nm",
    "band_lowest_nm",
    "band_low_nm",
    "band_high_nm",
    "band_beyond_dm_nm",
    "band_beyond_wfs_nm",
    "edge_nm",
    "spider_nm",
)
#: The bands' names and their lower edges: 0, 5 cycles per pupil, half the DM's cut-off, the
#: cut-off, the WFS's Nyquist frequency (each band up to the next edge).
BANDS = ("band_lowest_nm", "band_low_nm", "band_high_nm", "band_beyond_dm_nm", "band_beyond_wfs_nm")
#: The highest Noll index of the low orders (radial order 5).
LOW_ORDER_NOLL = 21


def _piston_rms_squared(regions: scipy.sparse.csr_matrix, weights, wavefront) -> float:
    """The mean square of the piecewise-constant wavefront of each region's mean (``regions``:
    regions x pixels, each pixel's transmission in at most one), over the whole aperture's
    ``weights``, its own mean taken out."""
    mass = regions @ weights
    mean = (regions @ (weights * wavefront)) / np.where(mass > 0, mass, 1)
    total = float(np.sum(mass))
    average = float(np.sum(mass * mean)) / total
    return float(np.sum(mass * (mean - average) ** 2))


class ResidualSubspaces:
    """The residual's RMS in each subspace and region of `COLUMNS`.

    Parameters
    ----------
    grid : hcipy.Grid
        The pupil grid (``size`` pixels across ``diameter``).
    modes : psisim.optics.pupil_modes.PupilModes
        The aperture's weights, piston, tip and tilt.
    fragments, segments : scipy.sparse matrix, (pixels, regions)
        The pupil fragments' and the segments' transmission on ``grid``.
    band_edges : sequence of float
        The bands' lower edges after 0 [cycles per pupil]: 5, half the DM's cut-off, the
        cut-off, the WFS's Nyquist frequency.
    edge, spider : ndarray of bool
        The pixels of the outer ring and of the spider shadows.
    """

    columns = COLUMNS

    def __init__(self, grid, modes, fragments, segments, band_edges, edge, spider):
        self.grid, self.modes, self.weights = grid, modes, modes.weights
        # Regions by pixels, stored transposed (regions x pixels): one product per projection.
        self.petals = petal_modes(fragments, modes)
        self.segments = scipy.sparse.csr_matrix(scipy.sparse.csc_matrix(segments).T)
        self.edge, self.spider = np.asarray(edge, bool), np.asarray(spider, bool)
        diameter = float(np.ptp(grid.x) + grid.delta[0])
        zernikes = hcipy.make_zernike_basis(LOW_ORDER_NOLL, diameter, grid, starting_mode=1)
        low = orthonormalised(np.asarray(zernikes.transformation_matrix).T, self.weights)
        self.low_orders = low[3:]  # Noll 4-21, orthogonal to piston, tip and tilt
        self.shape = tuple(grid.shape)
        across = self.shape[0]
        frequency = np.fft.fftfreq(across, 1 / across)  # cycles per pupil: the grid spans it
        radius = np.hypot(*np.meshgrid(frequency, frequency, indexing="ij"))
        edges = (0.0, *band_edges, math.inf)
        self.band_of = np.digitize(radius, edges[1:-1])  # 0 .. len(BANDS) - 1
        self.band_edges = tuple(band_edges)

    @classmethod
    def of(cls, config, grid, aperture, modes, segments=None) -> ResidualSubspaces:
        """For a configuration's pupil: its fragments, segments (`psisim.optics.pupils.
        segment_matrix`, made when not given: half a minute for TMT's 492), DM cut-off and WFS
        sampling."""
        pitch = config.diameter / config.actuators_across
        cut_off = config.actuators_across / 2
        # Ascending even for small test systems (a band can then be empty).
        edges = tuple(np.maximum.accumulate([5.0, cut_off / 2, cut_off, config.pupil_px / 2]))
        return cls(
            grid,
            modes,
            pupils.pupil_fragments(config, grid, aperture),
            pupils.segment_matrix(config, grid) if segments is None else segments,
            edges,
            pupils.outer_ring(grid, aperture, pitch),
            pupils.spider_shadows(config, grid, aperture, pitch),
        )

    def _region_rms(self, region: np.ndarray, wavefront: np.ndarray) -> float:
        weights = self.weights[region]
        total = np.sum(weights)
        return math.sqrt(np.sum(weights * wavefront[region] ** 2) / total) if total else math.nan

    def columns_of(self, wavefront: np.ndarray) -> dict:
        """The RMS [nm] of ``wavefront`` [m] in each of `COLUMNS`."""
        weights = self.weights
        residual = np.asarray(wavefront, float)
        residual = residual - np.sum(weights * residual)
        tip_tilt = self.modes.tip_tilt @ (weights * residual)
        low = self.low_orders @ (weights * residual)
        field = np.fft.fft2((np.sqrt(weights) * residual).reshape(self.shape))
        power = (
            np.bincount(self.band_of.ravel(), (np.abs(field) ** 2).ravel(), minlength=len(BANDS))
            / field.size
        )
        values = {
            "tip_tilt_nm": math.sqrt(np.sum(tip_tilt**2)),
            "petal_nm": math.sqrt(np.sum((self.petals @ (weights * residual)) ** 2)),
            "segment_piston_nm": math.sqrt(_piston_rms_squared(self.segments, weights, residual)),
            "low_order_nm": math.sqrt(np.sum(low**2)),
            **{name: math.sqrt(p) for name, p in zip(BANDS, power, strict=True)},
            "edge_nm": self._region_rms(self.edge, residual),
            "spider_nm": self._region_rms(self.spider, residual),
        }
        return {name: value * 1e9 for name, value in values.items()}


class ResidualMaps:
    """Per-pixel and per-actuator statistics accumulated over a run: the residual's temporal mean
    and mean square at each pupil pixel (each step's piston over the aperture taken out), and
    each actuator's mean square and peak stroke.

    Parameters
    ----------
    weights : ndarray
        The aperture's weights (sum 1) on the pupil's pixels.
    actuators : int
    """

    def __init__(self, weights: np.ndarray, actuators: int):
        self.weights = np.asarray(weights, float)
        pixels = self.weights.size
        self.steps = 0
        self.residual_sum = np.zeros(pixels)
        self.residual_square_sum = np.zeros(pixels)
        self.stroke_square_sum = np.zeros(actuators)
        self.stroke_peak = np.zeros(actuators)

    def add(self, residual: np.ndarray, strokes: np.ndarray) -> None:
        """One step's residual wavefront [m] and DM strokes [m]."""
        residual = np.asarray(residual, float)
        residual = residual - np.sum(self.weights * residual)
        strokes = np.asarray(strokes, float)
        self.steps += 1
        self.residual_sum += residual
        self.residual_square_sum += residual**2
        self.stroke_square_sum += strokes**2
        np.maximum(self.stroke_peak, np.abs(strokes), out=self.stroke_peak)

    def include(self, other: ResidualMaps | None) -> None:
        """Take in another stretch of the run's maps (a segment's)."""
        if other is None:
            return
        self.steps += other.steps
        self.residual_sum += other.residual_sum
        self.residual_square_sum += other.residual_square_sum
        self.stroke_square_sum += other.stroke_square_sum
        np.maximum(self.stroke_peak, other.stroke_peak, out=self.stroke_peak)

    def residual_variance(self) -> np.ndarray:
        """The residual's temporal variance at each pixel [m^2]."""
        mean = self.residual_sum / max(self.steps, 1)
        return np.maximum(self.residual_square_sum / max(self.steps, 1) - mean**2, 0)

    def residual_mean(self) -> np.ndarray:
        """The residual's temporal mean at each pixel [m] (what the loop leaves in place)."""
        return self.residual_sum / max(self.steps, 1)

    def stroke_rms(self) -> np.ndarray:
        """Each actuator's RMS stroke over the run [m]."""
        return np.sqrt(self.stroke_square_sum / max(self.steps, 1))
