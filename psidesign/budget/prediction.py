"""The residual a local linear predictor leaves under frozen flow: the budget's model of psisim's
predictive controller (`psisim.control.predictive`), in the Fourier domain.

The controller commands each actuator's pseudo-open-loop value p frames ahead (p the loop's
delay) predicted as a linear combination, learned by ridge-regularised least squares, of the
last h values of the actuators within a radius of it. On an unbounded grid that predictor is
shift-invariant: with the stencil's offsets r_j and lags n = 0 .. h-1, a Fourier component of
the turbulence of spatial frequency f that frozen flow moves at v, exp(i (2 pi f . x - omega k))
at frame k with omega = 2 pi f . v T, is read as

    P(f, omega) = sum_jn c_jn exp(i (2 pi f . r_j + omega n)),  its target exp(-i omega p),

and the commands, the predictions smoothed by the controller's gain g,
L(omega) = g / (1 - (1 - g) exp(i omega)), leave W(f) |exp(-i omega p) - L P|^2 of it (summed
over the layers, each with its share of W). What the pyramid aliases into the band
(`residual_psd.aliasing_orders`: the component f_k read as f, turning at 2 pi f_k . v T) passes
as |L P|^2, and the photon noise, white in time, as sum_nn' a_n a_n'^* rho_(n - n') with
a_n = sum_j c_jn exp(i 2 pi f . r_j) and rho the smoothing's correlation.

The coefficients are what the controller's fit converges to on long telemetry: the normal
equations of the expected covariances (the same sums over the spectra), the ridge
``regularisation`` x the regressors' mean square, shrinking towards persistence, as in
`psisim.control.predictive.LocalPredictor.fit`. As psisim's breakdown defines the terms
(`psisim.studies.breakdown`: each source switched off in turn, the predictor learning again in
each variant), the servo-lag is the error of the predictor learned on the turbulence alone, the
aliasing what learning with the aliased spectrum too adds, the noise what learning with the
photon noise as well adds; the three spectra sum to the residual of the predictor the full
loop learns.

What the model leaves out: the pupil's edge (actuators there have fewer neighbours), the
finite telemetry it learns from, and any evolution of the turbulence other than frozen flow
(under which a long enough history predicts exactly; boiling would not).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from psidesign.budget import residual_psd
from psidesign.budget.residual_psd import AOModel, FrequencyGrid


@dataclass(frozen=True)
class LocalPredictorModel:
    """The predictor: its stencil (actuators within ``radius`` pitches), ``history`` frames,
    ridge ``regularisation`` (relative to the regressors' mean square), and the controller's
    ``gain`` g: the command (1 - g) a + g p_hat, the predictions low-passed by
    L(omega) = g / (1 - (1 - g) exp(i omega)) for a component exp(-i omega k) (1: the
    prediction itself)."""

    radius: float
    history: int
    regularisation: float
    gain: float = 1.0

    def describe(self) -> str:
        """Its parameters, in words."""
        return (
            f"actuators within {self.radius:g} pitch(es), {self.history} frames of history, "
            f"ridge {self.regularisation:g}, gain {self.gain:g}"
        )

    def smoothing(self, omega) -> np.ndarray:
        """L(omega): what of a prediction turning omega a frame the commands carry."""
        return self.gain / (1 - (1 - self.gain) * np.exp(1j * np.asarray(omega)))

    def noise_correlation(self) -> np.ndarray:
        """(history, history) the commands' correlation of white noise predicted at lags n and
        n': the mean over omega of |L|^2 exp(i omega (n - n')), g / (2 - g) (1 - g)^|n - n'|."""
        lags = np.arange(self.history)
        return self.gain / (2 - self.gain) * (1 - self.gain) ** np.abs(lags[:, None] - lags)

    def offsets(self, pitch: float) -> np.ndarray:
        """(actuators, 2) the stencil's offsets [m] on a square grid of ``pitch``, itself
        first."""
        reach = int(np.floor(self.radius))
        steps = np.arange(-reach, reach + 1)
        x, y = (a.ravel() for a in np.meshgrid(steps, steps))
        keep = np.hypot(x, y) <= self.radius + 1e-9
        order = np.argsort(np.hypot(x[keep], y[keep]), kind="stable")
        return np.column_stack([x[keep], y[keep]])[order] * pitch


@dataclass(frozen=True)
class PredictionSpectra:
    """The three terms' spectra [nm^2 m^2] on the budget's grid (see the module docstring)."""

    servo_lag: np.ndarray
    aliasing: np.ndarray
    noise: np.ndarray


class FourierPredictor:
    """The predictor on the band's Fourier components (see the module docstring): the normal
    equations of the turbulence, its aliasing and the photon noise, the coefficients a long
    telemetry of them teaches, and the power each leaves at each point of the band."""

    def __init__(self, grid: FrequencyGrid, model: AOModel, predictor: LocalPredictorModel):
        self.predictor = predictor
        inside = residual_psd.controlled(grid, model)
        #: The band's points [1/m], flattened.
        self.fx, self.fy = fx, fy = grid.fx[inside], grid.fy[inside]
        #: The stencil's offsets [m], itself first.
        self.offsets = offsets = predictor.offsets(model.mirror_pitch)
        self.history, self.horizon = predictor.history, model.delay_frames
        # exp(i 2 pi f . r_j) at the band's points: every component is read there, aliased or
        # not.
        self.spatial = np.exp(
            2j * np.pi * (np.outer(fx, offsets[:, 0]) + np.outer(fy, offsets[:, 1]))
        )
        self.turbulence = list(_moving(model, fx, fy, residual_psd.turbulence_nm2(fx, fy, model)))
        self.aliased = [
            component
            for kx, ky, weight in residual_psd.aliasing_orders(
                grid, model, lambda kx, ky: residual_psd.turbulence_nm2(kx, ky, model)
            )
            for component in _moving(model, kx, ky, weight)
        ]
        self.noise = residual_psd.measurement_noise_psd(grid, model)[inside]
        self.size = len(offsets) * self.history
        self._normal = {
            "turbulence": self._normal_equations(self.turbulence),
            "aliasing": self._normal_equations(self.aliased),
            "noise": (  # white in time: no covariance between lags
                np.kron(self._spatial_covariance(self.noise), np.eye(self.history)),
                np.zeros(self.size),
            ),
        }

    def _spatial_covariance(self, weights: np.ndarray) -> np.ndarray:
        """(stencil, stencil) sum over the band's points of w exp(i 2 pi f . (r_j - r_j'))."""
        return (self.spatial.T @ (weights[:, None] * self.spatial.conj())).real

    def _normal_equations(self, components):
        """The regressors' covariance and their covariance with the target, both sums over
        the components of w exp(i omega m) (the moments, m the lags between them)."""
        history = self.history
        lags = np.arange(-(history - 1), history + self.horizon)
        moments = sum(weight * np.exp(1j * np.outer(lags, omega)) for omega, weight in components)
        at = dict(zip(lags.tolist(), moments, strict=True))
        # A block depends only on the lags' difference: one for each of the 2h - 1.
        block = {lag: self._spatial_covariance(at[lag]) for lag in range(-(history - 1), history)}
        stencil = len(self.offsets)
        matrix = np.empty((stencil, history, stencil, history))
        for n in range(history):
            for m in range(history):
                matrix[:, n, :, m] = block[n - m]
        cross = np.stack([self.spatial.T @ at[n + self.horizon] for n in range(history)], axis=1)
        return matrix.reshape(self.size, self.size), cross.real.ravel()

    def learned(self, *disturbances: str) -> np.ndarray:
        """(stencil, history) the coefficients a long telemetry of ``disturbances`` (of
        "turbulence", "aliasing", "noise") teaches: the ridge towards persistence, as
        `psisim.control.predictive.LocalPredictor.fit`'s."""
        matrix = sum(self._normal[name][0] for name in disturbances)
        cross = sum(self._normal[name][1] for name in disturbances)
        persistence = np.zeros(self.size)
        persistence[0] = 1.0  # itself, now: the stencil's first offset, the first lag
        ridge = self.predictor.regularisation * np.trace(matrix) / self.size
        change = np.linalg.solve(matrix + ridge * np.eye(self.size), cross - matrix @ persistence)
        return (persistence + change).reshape(len(self.offsets), self.history)

    def left(self, coefficients: np.ndarray, disturbance: str) -> np.ndarray:
        """At each point of the band, the power [nm^2 m^2] of a disturbance that commands
        predicted with ``coefficients`` leave: of the turbulence, its value ``horizon`` frames
        ahead missed; of the aliasing and the noise, what passes into the commands."""
        per_lag = self.spatial @ coefficients  # (points, lags)
        if disturbance == "noise":
            correlation = self.predictor.noise_correlation()
            passed = np.einsum("pn,nm,pm->p", per_lag, correlation, per_lag.conj()).real
            return self.noise * passed
        components = self.turbulence if disturbance == "turbulence" else self.aliased
        total = np.zeros(len(per_lag))
        lags = np.arange(self.history)
        for omega, weight in components:
            read = np.sum(per_lag * np.exp(1j * np.outer(omega, lags)), axis=1)
            aim = np.exp(-1j * omega * self.horizon) if disturbance == "turbulence" else 0.0
            total += weight * np.abs(aim - self.predictor.smoothing(omega) * read) ** 2
        return total

    def residual(self, *disturbances: str) -> np.ndarray:
        """What the predictor learned on ``disturbances`` leaves of them, at each point."""
        coefficients = self.learned(*disturbances)
        return sum(self.left(coefficients, name) for name in disturbances)


def spectra(
    grid: FrequencyGrid, model: AOModel, predictor: LocalPredictorModel
) -> PredictionSpectra:
    """The servo-lag, aliasing and noise spectra of the predictor on the budget's grid, as
    psisim's breakdown defines them (see the module docstring)."""
    fourier = FourierPredictor(grid, model, predictor)
    servo = fourier.residual("turbulence")
    with_aliasing = fourier.residual("turbulence", "aliasing")
    full = fourier.residual("turbulence", "aliasing", "noise")
    return PredictionSpectra(
        servo_lag=residual_psd.in_band(grid, model, servo),
        aliasing=residual_psd.in_band(grid, model, with_aliasing - servo),
        noise=residual_psd.in_band(grid, model, full - with_aliasing),
    )


def _moving(model: AOModel, fx, fy, spectrum):
    """(omega, weight) of a frozen-flow spectrum's components at (fx, fy) [1/m] for each
    layer: their turn a frame, 2 pi f . v T [rad], and their spectrum [nm^2 m^2] times the
    layer's share. An aliased component, read at the band's point f, turns as its own f_k: its
    (fx, fy) here are f_k's."""
    period = 1 / model.frame_rate
    for fraction, vx, vy in model.layers:
        yield 2 * np.pi * (fx * vx + fy * vy) * period, fraction * spectrum
