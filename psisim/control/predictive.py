"""Predictive control: the DM's commands from a data-driven linear prediction of the turbulence
one loop delay ahead, in place of the integrator's last measurement.

The predictor (`LocalPredictor`) is a spatially local form of the empirical orthogonal functions
of Guyon & Males (2017, arXiv:1707.00570): each actuator's pseudo-open-loop command a ``horizon``
of frames ahead is a least-squares linear combination of the last ``history`` pseudo-open-loop
commands of the actuators within ``radius`` pitches of it (itself included), ridge-regularised,
learned from the loop's own telemetry. Under frozen flow the turbulence moves a small fraction of
a pitch per frame, so a neighbourhood's recent past predicts an actuator's near future: the
prediction error falls with the history (a test). A full EOF over every actuator (11,000 for
PSI-Red, times the history) would be a 10^8-10^9-coefficient filter; the local one has 11,000
small ones.

The controller (`PredictiveController`) closes the loop as the integrator does until it has
``training`` frames of telemetry, then commands the prediction: with the residual's command
``r = R s`` (what the DM has too much) the pseudo-open-loop command of a frame is ``p = c - r``
(the commands acting during it less the residual), and the command that will act ``delay``
frames later is ``(1 - g) a + g p_hat`` (``a`` the last one scheduled, ``g`` the predictive
gain: 1 commands the prediction itself). Every ``refresh`` frames it learns again from the last
``window`` frames. The fallback: a predictor whose error on the window's last fifth (not fitted)
is not below that of persistence (predicting that nothing changes) is not used, and a frame
whose residual exceeds `DIVERGENCE` times the window's stops the prediction; either way the
integrator runs until the next refresh.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable

import numpy as np
import scipy.spatial

#: The share of the training window held out to validate a fitted predictor.
VALIDATION_SHARE = 0.2
#: A frame whose residual (RMS of its command) is over this many times the window's RMS
#: residual when the predictor was fitted stops the prediction until the next refresh.
DIVERGENCE = 3.0


class LocalPredictor:
    """Each actuator's value ``horizon`` frames ahead from its neighbours' last ``history``
    values (see the module docstring).

    Parameters
    ----------
    positions : ndarray, (actuators, 2)
        The actuators' positions, in pitches.
    radius : float
        Neighbours within it [pitches] are regressors (itself always).
    history : int
        Frames of each neighbour's past used.
    horizon : int
        Frames ahead predicted.
    regularisation : float
        Ridge term, relative to the regressors' mean square.
    """

    def __init__(
        self, positions, radius: float, history: int, horizon: int, regularisation: float = 1e-4
    ):
        if history < 1 or horizon < 1:
            raise ValueError("a predictor needs a history and a horizon of at least one frame")
        self.positions = positions = np.asarray(positions, float)
        self.history, self.horizon, self.regularisation = history, horizon, regularisation
        tree = scipy.spatial.cKDTree(positions)
        neighbours = tree.query_ball_point(positions, radius + 1e-9)
        width = max(len(n) for n in neighbours)
        count = len(positions)
        # Padded with index ``count``: a column of zeros appended to each frame.
        self.neighbours = np.full((count, width), count)
        for index, near in enumerate(neighbours):
            self.neighbours[index, : len(near)] = sorted(near)
        #: Where each actuator is among its own neighbours (the persistence coefficient).
        self._itself = self.neighbours == np.arange(count)[:, None]
        self.coefficients = np.zeros((count, history, width))
        self.coefficients[:, 0, :] = self._itself

    def _regressors(self, padded: np.ndarray, ends: np.ndarray, rows=slice(None)) -> np.ndarray:
        """(len(ends), actuators of ``rows``, history, width): each actuator's neighbours over
        the ``history`` frames ending at each of ``ends`` (the latest first), from a `_padded`
        series."""
        lags = ends[:, None] - np.arange(self.history)[None, :]  # (samples, history)
        picked = padded[lags[:, :, None, None], self.neighbours[rows][None, None]]
        return picked.transpose(0, 2, 1, 3)

    def fit(self, series: np.ndarray, chunk: int = 1024) -> None:
        """Learn from ``series`` (frames, actuators): every frame with a full history and a
        target ``horizon`` later (``chunk`` actuators at a time, to bound the memory)."""
        series = np.asarray(series, float)
        ends = np.arange(self.history - 1, len(series) - self.horizon)
        if len(ends) < 2:
            raise ValueError("too short a series to learn a predictor from")
        padded = _padded(series)
        # The change from now: the ridge then shrinks the prediction towards persistence.
        targets = series[ends + self.horizon] - series[ends]  # (samples, actuators)
        count, width = self.neighbours.shape
        size = self.history * width
        for start in range(0, count, chunk):
            rows = slice(start, min(start + chunk, count))
            # (actuators, samples, history x width): the latest frame first
            flat = self._regressors(padded, ends, rows).transpose(1, 0, 2, 3)
            flat = flat.reshape(flat.shape[0], len(ends), size)
            normal = np.matmul(flat.transpose(0, 2, 1), flat)  # batched BLAS
            scale = np.einsum("aii->a", normal) / size
            ridge = self.regularisation * np.maximum(scale, np.finfo(float).tiny)
            normal[:, np.arange(size), np.arange(size)] += ridge[:, None]
            right = np.matmul(flat.transpose(0, 2, 1), targets[:, rows].T[..., None])[..., 0]
            solved = np.linalg.solve(normal, right[..., None])[..., 0]
            self.coefficients[rows] = solved.reshape(-1, self.history, width)
        self.coefficients[:, 0, :] += self._itself  # + now

    def predict(self, recent: np.ndarray) -> np.ndarray:
        """The prediction ``horizon`` frames after the last of ``recent`` (frames, actuators;
        at least ``history`` of them)."""
        padded = _padded(np.asarray(recent, float)[-self.history :])[::-1]
        return np.einsum("ahw,haw->a", self.coefficients, padded[:, self.neighbours])

    def error(self, series: np.ndarray) -> tuple[float, float]:
        """The RMS error of its predictions over ``series`` and that of persistence (the last
        value as the prediction)."""
        series = np.asarray(series, float)
        ends = np.arange(self.history - 1, len(series) - self.horizon)
        regressors = self._regressors(_padded(series), ends)
        predicted = np.einsum("ahw,sahw->sa", self.coefficients, regressors)
        targets = series[ends + self.horizon]
        return (
            float(np.sqrt(np.mean((predicted - targets) ** 2))),
            float(np.sqrt(np.mean((series[ends] - targets) ** 2))),
        )


def _padded(series: np.ndarray) -> np.ndarray:
    """Frames of actuators with a column of zeros appended: what the padding index reads."""
    return np.concatenate([series, np.zeros((len(series), 1))], axis=1)


class PredictiveController:
    """The DM's loop with predictive control (see the module docstring).

    Parameters
    ----------
    reconstructor : matrix-like, (commands, measurements)
    gain : float
        The integrator's, while it runs.
    predictive_gain : float
        The share of the predicted command taken each frame (1: the prediction itself).
    delay_frames : int
    surface : callable
        The mirror's surface [m] for its commands [m].
    predictor : LocalPredictor
        Its ``horizon`` is the delay.
    training, refresh, window : int
        Frames of integrator telemetry before the first fit, between fits, and fitted on.
    dtype, sensor, removed
        As `psisim.control.controllers.Integrator`'s.
    """

    def __init__(
        self,
        reconstructor,
        gain: float,
        predictive_gain: float,
        delay_frames: int,
        surface: Callable[[np.ndarray], np.ndarray],
        predictor: LocalPredictor,
        training: int,
        refresh: int,
        window: int,
        dtype=np.float64,
        sensor: str = "pyramid",
        removed: tuple[np.ndarray, np.ndarray] | None = None,
    ):
        if predictor.horizon != delay_frames:
            raise ValueError("the predictor's horizon is the loop's delay")
        if window < predictor.history + predictor.horizon + 2 or training < window:
            raise ValueError("the training and the window must hold a few histories")
        self.reconstructor, self.gain, self.surface = reconstructor, gain, surface
        self.predictive_gain, self.predictor = predictive_gain, predictor
        self.training, self.refresh, self.window = training, refresh, window
        self.dtype, self.sensor, self.removed = dtype, sensor, removed
        commands = reconstructor.shape[0]
        self.commands = np.zeros(commands)
        self.pending = [np.zeros(commands) for _ in range(delay_frames - 1)]
        self.telemetry: deque = deque(maxlen=window)
        self.residuals: deque = deque(maxlen=window)  # each frame's residual RMS [m]
        self.fitted_residual = math.inf
        self.frames = 0
        self.predicting = False
        #: Each fit: (frame, its validation error, persistence's, whether it is used).
        self.fits: list[tuple[int, float, float, bool]] = []

    def wavefront(self) -> np.ndarray:
        """The mirror's contribution to the wavefront now [m]: twice its surface."""
        return 2 * self.surface(self.commands)

    def _scheduled(self) -> np.ndarray:
        return self.pending[-1] if self.pending else self.commands

    def measure(self, measurements: dict) -> None:
        """A frame's measurements: its pseudo-open-loop command joins the telemetry; the
        command for ``delay`` frames on joins the delay line."""
        residual = self._residual(measurements)
        self.telemetry.append(self.commands - residual)
        self.residuals.append(float(np.sqrt(np.mean(residual**2))))
        self.frames += 1
        if self.frames >= self.training and (self.frames - self.training) % self.refresh == 0:
            self._fit()
        elif self.predicting and self.residuals[-1] > DIVERGENCE * self.fitted_residual:
            self.predicting = False
            self.fits.append((self.frames, math.nan, math.nan, False))
        last = self._scheduled()
        if self.predicting:
            history = self.predictor.history  # the last frames only: not the whole window
            recent = np.array([self.telemetry[-back] for back in range(history, 0, -1)])
            predicted = self.predictor.predict(recent)
            if self.removed is not None:
                patterns, overlap = self.removed
                predicted = predicted - patterns @ (overlap @ predicted)
            command = (1 - self.predictive_gain) * last + self.predictive_gain * predicted
        else:
            command = last - self.gain * residual
        self.pending.append(command)

    def predict_from_now(self, telemetry: np.ndarray) -> None:
        """Command predictions from the next frame on, with the predictor as it is and
        ``telemetry`` (frames, commands) as the loop's past, no refresh due before ``refresh``
        frames and no divergence stop: what `psisim.studies.bench` times."""
        self.telemetry = deque(np.asarray(telemetry, float), maxlen=self.window)
        self.residuals = deque([0.0] * len(self.telemetry), maxlen=self.window)
        self.frames = self.training + 1
        self.fitted_residual = math.inf
        self.predicting = True

    def settle_measure(self, measurements: dict) -> None:
        """A frame of `psisim.engines.loop.Loop.settle`: an integrator's step, its telemetry
        untouched (the settled residual is a lag-free loop's, whatever the controller)."""
        residual = self._residual(measurements)
        self.pending.append(self._scheduled() - self.gain * residual)

    def _residual(self, measurements: dict) -> np.ndarray:
        """The residual's command, R s, free of the removed modes."""
        residual = self.reconstructor @ np.asarray(measurements[self.sensor]).astype(self.dtype)
        residual = np.asarray(residual, float)
        if self.removed is not None:
            patterns, overlap = self.removed
            residual = residual - patterns @ (overlap @ residual)
        return residual

    def _fit(self) -> None:
        series = np.array(self.telemetry)
        held = max(int(len(series) * VALIDATION_SHARE), self.predictor.history + 2)
        previous = self.predictor.coefficients
        self.predictor.fit(series[:-held])
        predicted, persistence = self.predictor.error(series[-held - self.predictor.history :])
        use = bool(np.isfinite(predicted) and predicted < persistence)
        if not use:
            self.predictor.coefficients = previous
        self.predicting = use
        self.fitted_residual = float(np.sqrt(np.mean(np.square(self.residuals))))
        self.fits.append((self.frames, predicted, persistence, use))

    def advance(self) -> None:
        """End of the frame: the oldest scheduled command acts."""
        self.commands = self.pending.pop(0)

    def state(self) -> dict:
        """Everything a resumed run needs."""
        return {
            "commands": np.array(self.commands),
            "pending": [np.array(p) for p in self.pending],
            "telemetry": [np.array(t) for t in self.telemetry],
            "residuals": list(self.residuals),
            "fitted_residual": self.fitted_residual,
            "frames": self.frames,
            "predicting": self.predicting,
            "coefficients": np.array(self.predictor.coefficients),
            "fits": list(self.fits),
        }

    def restore(self, state: dict) -> None:
        """Take back a `state`."""
        self.commands = state["commands"]
        self.pending = list(state["pending"])
        self.telemetry = deque(state["telemetry"], maxlen=self.window)
        self.residuals = deque(state["residuals"], maxlen=self.window)
        self.fitted_residual = state["fitted_residual"]
        self.frames, self.predicting = state["frames"], state["predicting"]
        self.predictor.coefficients = state["coefficients"]
        self.fits = list(state["fits"])


def actuator_positions(influence, grid, pitch: float) -> np.ndarray:
    """The actuators' positions [pitches]: their influence functions' centroids on the grid."""
    weights = np.asarray(influence.sum(axis=0)).ravel()
    x = np.asarray(influence.T @ np.asarray(grid.x)).ravel() / weights
    y = np.asarray(influence.T @ np.asarray(grid.y)).ravel() / weights
    return np.column_stack([x, y]) / pitch
