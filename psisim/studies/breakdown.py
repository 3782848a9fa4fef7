"""The simulation's own error breakdown: a run's residual split into the budget's terms by
controlled variants of the same run (same seed, same turbulence), in the manner of COMPASS's ROKET
(Ferreira et al. 2018, JATIS 4, 049004), which propagates each error source separately; here each
source is switched off in turn and its term is the quadrature difference:

- **fitting**: the DM's least-squares fit of the turbulence alone, no loop (`DMFit`);
- **noise**: the run against the same run without photon noise (A^2 - B^2);
- **aliasing**: without noise, the WFS seeing all of the residual against seeing it without the
  turbulence's part the DM cannot fit, its out-of-band phase (B^2 - C^2);
- **servo-lag**: that last run against the same with the turbulence frozen (no wind: the loop's
  delay costs nothing) (C^2 - D^2);
- **other**: what the frozen run leaves beyond its own fitting error (D^2 - its fitting^2): the
  reconstructor's regularisation, the pyramid's nonlinearity, the static aberrations after the
  loop, the DM's unsensed tip/tilt.

The five add in quadrature to the run's residual by construction (the differences telescope) when
no difference is negative; a negative one (a variant that did worse without its source: the
sources interact) is reported as 0 and the sum then misses the run's residual, which the output
keeps beside it (``total_nm`` against ``simulated_nm``). Residuals are piston-removed RMS over the
pupil, averaged in square over the steps after ``burn_in`` of them.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from psidesign.budget.error_budget import NOISE_TERM

#: The terms, in the order the budget lists them, with the budget's term names.
TERMS = {
    "fitting": "DM fitting",
    "servo_lag": "servo-lag",
    "aliasing": "WFS aliasing",
    "noise": NOISE_TERM,
}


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


def _variant_residual(loop, watch: TurbulenceWatch, steps: int, burn_in: int, removed: int):
    """Mean-square residual [m^2] of a loop over its steps after ``burn_in``, and the
    mean-square of the DM fit's residual of its turbulence over the same steps (its first
    ``removed`` modes taken out, as the turbulence has them)."""
    residual, fitting = [], []
    with loop.stepping():
        for index in range(steps):
            frame = loop.step()
            if index < burn_in:
                continue
            residual.append((frame["wfe_nm"] * 1e-9) ** 2)
            fitting.append(loop.modes.mean_square(watch.out_of_band, removed))
    return float(np.mean(residual)), float(np.mean(fitting))


def breakdown(config, store, engine, steps: int, burn_in: int, progress=None) -> dict:
    """The residual of ``steps`` steps of ``config`` split into fitting, servo-lag, aliasing,
    noise and other [nm], with the run's own residual (``simulated_nm``) and the terms'
    quadrature sum (``total_nm``); ``engine`` a `psisim.engines.assembly.EngineKind`."""
    from psisim.engines.loop import LoopOptions

    frozen = dataclasses.replace(config, layers=tuple((c, 0.0, 0.0) for c, _, _ in config.layers))
    removed = 1 if config.tip_tilt_removed else 3  # the turbulence's own modes left out
    fit, variants = None, {}
    for name, of, photon_noise, in_band in (  # one loop at a time: PSI-Red's are large
        ("full", config, True, False),
        ("noiseless", config, False, False),
        ("in_band", config, False, True),
        ("frozen", frozen, False, True),
    ):
        if progress is not None:
            progress(f"variant {name}: {steps} steps")
        watch = TurbulenceWatch(fit, in_band)
        options = LoopOptions(photon_noise=photon_noise, pyramid_view=watch)
        loop = engine.build(of, store, options=options)
        if fit is None:  # the first loop's DM, the same in every variant
            watch.fit = fit = DMFit(loop.deformable_mirror.influence, loop.modes.weights)
        variants[name] = _variant_residual(loop, watch, steps, burn_in, removed)
        del loop

    def difference(high, low):
        return math.sqrt(max(high - low, 0.0)) * 1e9

    full, noiseless, in_band, still = (
        variants[n] for n in ("full", "noiseless", "in_band", "frozen")
    )
    terms = {
        "fitting_nm": math.sqrt(full[1]) * 1e9,
        "servo_lag_nm": difference(in_band[0], still[0]),
        "aliasing_nm": difference(noiseless[0], in_band[0]),
        "noise_nm": difference(full[0], noiseless[0]),
        "other_nm": difference(still[0], still[1]),
    }
    terms["total_nm"] = math.sqrt(sum(value**2 for value in terms.values()))
    terms["simulated_nm"] = math.sqrt(full[0]) * 1e9
    return terms


def budget_terms(budget) -> dict:
    """The analytic budget's values of the same terms [nm], ``other`` the quadrature sum of its
    remaining terms (static aberrations, tip/tilt), and its total."""
    values = {term.name: term.wfe_nm for term in budget.terms}
    result = {f"budget_{key}_nm": values.get(name, 0.0) for key, name in TERMS.items()}
    result["budget_other_nm"] = math.sqrt(
        sum(value**2 for name, value in values.items() if name not in TERMS.values())
    )
    result["budget_total_nm"] = budget.total_wfe_nm
    return result
