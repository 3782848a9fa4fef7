"""The simulation's own error breakdown: a run's residual split into the budget's terms by
controlled variants of the same run (same seed, same turbulence), in the manner of COMPASS's ROKET
(Ferreira et al. 2018, JATIS 4, 049004), which propagates each error source separately; here each
source is switched off in turn and its term is the quadrature difference:

- **fitting**: the DM's least-squares fit of the turbulence alone, no loop (`DMFit`);
- **noise**: the run against the same run without photon noise (A^2 - B^2);
- **aliasing**: without noise, the WFS seeing all of the residual against seeing it without the
  turbulence's part the DM cannot fit, its out-of-band phase (B^2 - C^2), the same screens;
- **servo-lag**: that last run against itself without the loop's delay: at every
  `SETTLE_EVERY`-th step, the same screens held still and the loop iterated `SETTLE_ITERATIONS`
  noiseless frames on them (`psisim.engines.loop.Loop.settle`: what a loop with no lag and all the
  time it needs would leave), then let go on as before (C_s^2 - S^2 over those steps). Only the
  lag differs: the same screens, the same operating point, the same WFS view; a frozen
  turbulence then gives none (a property test), and anything that drifts in the run drifts in
  both (the definition before issue 29 set the run against a frozen screen's, so that a drift
  that only moving screens made was booked as servo-lag);
- **other**: what the settled loop leaves beyond the fitting error of the same steps
  (S^2 - their fitting^2): the reconstructor's regularisation, the pyramid's nonlinearity, the
  static aberrations after the loop.

The terms add in quadrature to the run's residual up to the sampling of the settled steps when no
difference is negative; a negative one (a variant that did worse without its source: the sources
interact) is reported as 0 and the sum then misses the run's residual, which the output keeps
beside it (``total_nm`` against ``simulated_nm``). Residuals are piston-removed RMS over the
pupil, averaged in square over the steps after ``burn_in`` of them.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

#: Steps between the servo-lag's settled steps, and the frames each is iterated (at gain 0.4,
#: (1 - 0.4)^12 = 0.2% of a step's error left; an order of magnitude below the terms).
SETTLE_EVERY, SETTLE_ITERATIONS = 20, 12


class DMFit:
    """The DM's least-squares fit of a wavefront over the pupil (its influence functions, the
    aperture's weights): the normal matrix factorised once."""

    def __init__(self, influence, weights: np.ndarray):
        matrix = scipy.sparse.csc_matrix(influence)
        self._weights = np.asarray(weights, float)
        weighted = scipy.sparse.diags(self._weights) @ matrix
        self._matrix, self._weighted = matrix, weighted.T.tocsr()
        self._solve = scipy.sparse.linalg.factorized((matrix.T @ weighted).tocsc())

    def fit(self, wavefront: np.ndarray) -> np.ndarray:
        """The DM surface closest to ``wavefront`` [m] over the pupil (weighted least squares)."""
        return self._matrix @ self._solve(self._weighted @ np.asarray(wavefront, float))

    def out_of_band(self, wavefront: np.ndarray) -> np.ndarray:
        """What the DM cannot fit of ``wavefront``: the wavefront less its fit."""
        return wavefront - self.fit(wavefront)


class TurbulenceWatch:
    """A loop's ``pyramid_view`` (`psisim.engines.loop.LoopOptions`) for the breakdown: it keeps
    each step's out-of-band part of the turbulence (what the DM cannot fit of it) and, with
    ``in_band``, shows the pyramid the residual less it."""

    def __init__(self, fit: DMFit, in_band: bool):
        self.fit, self.in_band = fit, in_band
        self.out_of_band = None

    def __call__(self, residual: np.ndarray, turbulence: np.ndarray) -> np.ndarray:
        self.out_of_band = self.fit.out_of_band(turbulence)
        return residual - self.out_of_band if self.in_band else residual


def _variant_residual(
    loop, watch: TurbulenceWatch, steps: int, burn_in: int, removed: int, settle: bool = False
) -> dict:
    """Mean-square residual [m^2] of a loop over its steps after ``burn_in`` (``residual``) and
    the mean square of the DM fit's residual of its turbulence over them (``fitting``, its first
    ``removed`` modes taken out, as the turbulence has them); with ``settle``, at every
    `SETTLE_EVERY`-th of them the run's residual, the settled loop's and the fitting error
    (``sampled``, ``settled``, ``sampled_fitting``)."""
    residual, fitting, sampled, settled, sampled_fitting = [], [], [], [], []
    with loop.stepping():
        for index in range(steps):
            frame = loop.step()
            if index < burn_in:
                continue
            residual.append((frame["wfe_nm"] * 1e-9) ** 2)
            fitting.append(loop.modes.mean_square(watch.out_of_band, removed))
            if settle and (index - burn_in) % SETTLE_EVERY == 0:
                sampled.append(residual[-1])
                sampled_fitting.append(fitting[-1])
                settled.append(loop.modes.mean_square(loop.settle(SETTLE_ITERATIONS)))
    means = {"residual": residual, "fitting": fitting}
    if settle:
        means |= {"sampled": sampled, "settled": settled, "sampled_fitting": sampled_fitting}
    return {name: float(np.mean(values)) for name, values in means.items()}


def breakdown(config, store, engine, steps: int, burn_in: int, progress=None) -> dict:
    """The residual of ``steps`` steps of ``config`` split into fitting, servo-lag, aliasing,
    noise and other [nm], with the run's own residual (``simulated_nm``) and the terms'
    quadrature sum (``total_nm``); ``engine`` a `psisim.engines.assembly.EngineKind`."""
    from psisim.engines.loop import LoopOptions

    removed = 1 if config.tip_tilt_removed else 3  # the turbulence's own modes left out
    fit, variants = None, {}
    for name, photon_noise, in_band in (  # one loop at a time: PSI-Red's are large
        ("full", True, False),
        ("noiseless", False, False),
        ("in_band", False, True),
    ):
        if progress is not None:
            progress(f"variant {name}: {steps} steps")
        watch = TurbulenceWatch(fit, in_band)
        options = LoopOptions(photon_noise=photon_noise, pyramid_view=watch)
        loop = engine.build(config, store, options=options)
        if fit is None:  # the first loop's DM, the same in every variant
            watch.fit = fit = DMFit(loop.deformable_mirror.influence, loop.modes.weights)
        variants[name] = _variant_residual(
            loop, watch, steps, burn_in, removed, settle=name == "in_band"
        )
        del loop

    def difference(high, low):
        return math.sqrt(max(high - low, 0.0)) * 1e9

    full, noiseless, in_band = (variants[n] for n in ("full", "noiseless", "in_band"))
    terms = {
        "fitting_nm": math.sqrt(full["fitting"]) * 1e9,
        "servo_lag_nm": difference(in_band["sampled"], in_band["settled"]),
        "aliasing_nm": difference(noiseless["residual"], in_band["residual"]),
        "noise_nm": difference(full["residual"], noiseless["residual"]),
        "other_nm": difference(in_band["settled"], in_band["sampled_fitting"]),
    }
    terms["total_nm"] = math.sqrt(sum(value**2 for value in terms.values()))
    terms["simulated_nm"] = math.sqrt(full["residual"]) * 1e9
    return terms
