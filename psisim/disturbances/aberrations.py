"""Non-atmospheric wavefront errors: primary segment pistons and a power-law phase screen.

- Segment pistons: independent normal draws, mean removed and scaled to exactly the requested
  RMS over the segments, as a surface on the primary (the wavefront is twice it), static or
  redrawn at a given interval (paper section 3.1: "random piston offsets from a normal
  distribution in order to ensure a particular RMS WFE").
- Phase screen: `psidesign.budget.static_aberrations.power_law_screen` (the one the budget's
  term is computed from), scaled to the requested peak-to-valley over the aperture, static or
  redrawn.

Every draw comes from the generator passed in; the same seed gives the same errors.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from psidesign.budget.static_aberrations import power_law_screen


def segment_pistons(
    count: int, rms: float, rng: np.random.Generator, visible: np.ndarray | None = None
) -> np.ndarray:
    """Piston of each segment [m of surface], zero mean and exactly ``rms`` RMS over the
    ``visible`` segments (all by default); a hidden one (Keck's central segment, behind the
    secondary) gets none."""
    visible = np.ones(count, bool) if visible is None else np.asarray(visible, bool)
    pistons = np.where(visible, rng.normal(size=count), 0.0)
    pistons[visible] -= pistons[visible].mean()
    spread = np.sqrt(np.mean(pistons[visible] ** 2))
    return pistons * (rms / spread) if spread > 0 else pistons


@dataclass(frozen=True)
class StaticErrors:
    """What the non-atmospheric errors are drawn from.

    Parameters
    ----------
    segment_piston_rms : float
        Surface RMS [m] of the segments' pistons (0: none).
    segment_piston_refresh : float or None
        Seconds between draws (None: drawn once).
    phase_peak_to_valley : float
        Of the power-law screen over the aperture [m of wavefront] (0: none).
    phase_psd_exponent : float
        The screen's power-law exponent.
    phase_refresh : float or None
        Seconds between draws (None: drawn once).
    """

    segment_piston_rms: float = 0.0
    segment_piston_refresh: float | None = None
    phase_peak_to_valley: float = 0.0
    phase_psd_exponent: float = -2.0
    phase_refresh: float | None = None

    @classmethod
    def of(cls, config) -> StaticErrors:
        return cls(
            config.segment_piston_rms,
            config.segment_piston_refresh,
            config.phase_peak_to_valley,
            config.phase_psd_exponent,
            config.phase_refresh,
        )


class Aberrations:
    """The non-atmospheric errors of a run, as a wavefront [m] on the pupil grid.

    Parameters
    ----------
    errors : StaticErrors
    grid : hcipy.Grid
    aperture : array_like
    segments : scipy.sparse matrix or None
        Each segment's transmission on the grid, (pixels, segments) (`psisim.optics.pupils`).
    rng : numpy.random.Generator
    """

    def __init__(self, errors: StaticErrors, grid, aperture, segments, rng: np.random.Generator):
        self.errors = errors
        self._shape = grid.shape
        self._inside = np.asarray(aperture) > 0.5
        self._segments = segments
        self._visible = None if segments is None else np.asarray(segments.sum(axis=0)).ravel() > 0
        self.rng = rng
        self._pistons_drawn_at = self._screen_drawn_at = None
        self.piston_wavefront = np.zeros(grid.size)
        self.screen_wavefront = np.zeros(grid.size)

    @staticmethod
    def _due(drawn_at, refresh, time) -> bool:
        return drawn_at is None or (refresh is not None and time - drawn_at >= refresh - 1e-12)

    def wavefront(self, time: float) -> np.ndarray:
        """The errors at ``time`` [m of wavefront], redrawn when their refresh time has come."""
        errors = self.errors
        if errors.segment_piston_rms > 0 and self._due(
            self._pistons_drawn_at, errors.segment_piston_refresh, time
        ):
            pistons = segment_pistons(
                self._segments.shape[1], errors.segment_piston_rms, self.rng, self._visible
            )
            self.piston_wavefront = 2 * (self._segments @ pistons)
            self._pistons_drawn_at = time
        if errors.phase_peak_to_valley > 0 and self._due(
            self._screen_drawn_at, errors.phase_refresh, time
        ):
            screen = power_law_screen(self._shape, errors.phase_psd_exponent, self.rng).ravel()
            inside = screen[self._inside]
            screen = (screen - inside.mean()) * errors.phase_peak_to_valley / np.ptp(inside)
            self.screen_wavefront = np.where(self._inside, screen, 0.0)
            self._screen_drawn_at = time
        return self.piston_wavefront + self.screen_wavefront

    def skip(self, times, until: float) -> None:
        """Draw the errors at each of ``times`` as a run stepping through them would."""
        for time in times:
            self.wavefront(time)

    def state(self) -> dict:
        return {
            key: getattr(self, key)
            for key in (
                "rng",
                "_pistons_drawn_at",
                "_screen_drawn_at",
                "piston_wavefront",
                "screen_wavefront",
            )
        }

    def restore(self, state: dict) -> None:
        for key, value in state.items():
            setattr(self, key, value)


class StaticWavefront:
    """A wavefront error [m] that does not change (`psisim.engines.loop.LoopOptions`)."""

    def __init__(self, wavefront: np.ndarray):
        self._wavefront = np.asarray(wavefront, dtype=float)

    def wavefront(self, time: float) -> np.ndarray:
        return self._wavefront

    def skip(self, times, until: float) -> None:
        """Nothing to move."""

    def state(self) -> None:
        return None

    def restore(self, state) -> None:
        """Nothing to take back."""
