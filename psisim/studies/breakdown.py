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
from psisim.disturbances.atmosphere import remove_modes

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


def _variant_residual(engine, steps: int, burn_in: int, fit: DMFit, sense_in_band=False):
    """Mean-square residual [m^2] of an engine's loop over its steps after ``burn_in``, and the
    mean-square of the DM fit's residual of its turbulence over the same steps. With
    ``sense_in_band``, the WFS sees the residual less the turbulence's out-of-band part."""
    out_of_band = []  # each step's, computed once as the step shows the WFS its wavefront

    def sensed(opd, turbulence):
        out_of_band.append(fit.out_of_band(turbulence))
        return opd - out_of_band[-1] if sense_in_band else opd

    engine.sensed = sensed
    modes = engine._modes[:1] if engine.config.tip_tilt_removed else engine._modes
    loop, fitting = [], []
    with engine.stepping():
        for index in range(steps):
            frame = engine.step()
            left = out_of_band.pop()
            if index < burn_in:
                continue
            loop.append((frame["wfe_nm"] * 1e-9) ** 2)
            left = remove_modes(left, modes, engine._weights)
            fitting.append(float(np.sum(engine._weights * left**2)))
    return float(np.mean(loop)), float(np.mean(fitting))


def breakdown(config, store, engine_class, steps: int, burn_in: int, progress=None) -> dict:
    """The residual of ``steps`` steps of ``config`` split into fitting, servo-lag, aliasing,
    noise and other [nm], with the run's own residual (``simulated_nm``) and the terms'
    quadrature sum (``total_nm``)."""
    frozen = dataclasses.replace(config, layers=tuple((c, 0.0, 0.0) for c, _, _ in config.layers))

    def engine(of, photon_noise=True):
        made = engine_class(of, store)
        made.photon_noise = photon_noise
        return made

    fit, variants = None, {}
    for name, of, photon_noise, in_band in (  # one engine at a time: PSI-Red's are large
        ("full", config, True, False),
        ("noiseless", config, False, False),
        ("in_band", config, False, True),
        ("frozen", frozen, False, True),
    ):
        if progress is not None:
            progress(f"variant {name}: {steps} steps")
        made = engine(of, photon_noise)
        fit = fit or DMFit(made.influence, made._weights)
        variants[name] = _variant_residual(made, steps, burn_in, fit, in_band)
        del made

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
