"""The budget's Fourier model of the predictive controller (`psidesign.budget.prediction`)
against psisim's predictor (`psisim.control.predictive.LocalPredictor`) on synthetic frozen flow:
series on the actuators of one period of the band's Fourier components, where the spatial mean
of the components' products vanishes and the model's sums are exact."""

import math

import numpy as np
import pytest

from psidesign.budget import residual_psd
from psidesign.budget.prediction import FourierPredictor, LocalPredictorModel
from psisim.control.predictive import LocalPredictor

PITCH = 0.5


def _model(layers=((1.0, 20.0, 5.0),), slope_noise=0.0):
    """An 8 m telescope with 16 actuators: its grid's period, 1 / step = 16 m, is 32 pitches."""
    return residual_psd.AOModel(
        diameter=8.0,
        actuator_pitch=PITCH,
        wfs_pitch=0.25,
        r0=0.15,
        outer_scale=30.0,
        layers=layers,
        frame_rate=1000.0,
        gain=0.4,
        delay_frames=1,
        slope_noise=slope_noise,
        wfs_wavelength=1.65e-6,
        modulation_radius_lambda_d=3.0,
    )


def _fourier(model, history=4, gain=1.0):
    grid = residual_psd.make_grid(model)
    return grid, FourierPredictor(grid, model, LocalPredictorModel(1.0, history, 1e-4, gain))


def _series(grid, fourier, frames, seed, moving=True):
    """(frames, actuators) complex: the band's components with random phases on one period of
    actuators, frozen flow at the model's layers (``moving``), or drawn anew each frame with
    the photon noise's spectrum (white in time)."""
    rng = np.random.default_rng(seed)
    period = round(1 / (grid.step * PITCH))
    index = (
        np.rint(fourier.fy / grid.step).astype(int) % period,
        np.rint(fourier.fx / grid.step).astype(int) % period,
    )
    series = np.zeros((frames, period * period), complex)
    sources = fourier.turbulence if moving else [(0.0 * fourier.fx, fourier.noise)]
    for omega, weight in sources:
        phase = rng.uniform(0, 2 * np.pi, len(omega))
        for frame in range(frames):
            if not moving:
                phase = rng.uniform(0, 2 * np.pi, len(omega))
            spectrum = np.zeros((period, period), complex)
            amplitude = np.sqrt(weight) * grid.step * np.exp(1j * (phase - omega * frame))
            np.add.at(spectrum, index, amplitude)
            series[frame] += (np.fft.ifft2(spectrum) * period**2).ravel()
    return series, period


def _predictor(period, history):
    x, y = np.meshgrid(np.arange(period), np.arange(period))
    positions = np.column_stack([x.ravel(), y.ravel()]).astype(float)
    interior = np.all((positions > 0) & (positions < period - 1), axis=1)
    return LocalPredictor(positions, 1.0, history, horizon=1), positions, interior


def _set(predictor, positions, fourier, coefficients):
    """Give every actuator the model's coefficients, its neighbours matched by offset."""
    offsets = fourier.offsets / PITCH
    for actuator, neighbours in enumerate(predictor.neighbours):
        for column, neighbour in enumerate(neighbours):
            if neighbour < len(positions):
                step = positions[neighbour] - positions[actuator]
                match = np.nonzero(np.all(np.isclose(offsets, step), axis=1))[0][0]
                predictor.coefficients[actuator, :, column] = coefficients[match]


def _commands(predictor, series, gain):
    """The controller's commands for each frame from the next: (1 - g) a + g p_hat, the
    prediction of the real and imaginary parts (the predictor's coefficients are real)."""
    history = predictor.history
    commands, last = [], 0.0
    for end in range(history, len(series)):
        recent = series[end - history : end]
        predicted = predictor.predict(recent.real) + 1j * predictor.predict(recent.imag)
        last = (1 - gain) * last + gain * predicted
        commands.append(last)
    return np.array(commands)


@pytest.mark.parametrize(("gain", "below_persistence"), [(1.0, 4.0), (0.6, 1.5)])
def test_the_error_the_model_states_is_what_its_coefficients_leave_of_frozen_flow(
    gain, below_persistence
):
    """Measured: 0.2% apart at gain 1 and 0.6% at 0.6; the commanded prediction leaves 0.023x
    of persistence's error variance at gain 1, 0.53x at 0.6 (whose smoothing lags)."""
    grid, fourier = _fourier(_model(), gain=gain)
    coefficients = fourier.learned("turbulence")
    stated = grid.integrate(fourier.left(coefficients, "turbulence"))
    series, period = _series(grid, fourier, 260, seed=1)
    predictor, positions, interior = _predictor(period, fourier.history)
    _set(predictor, positions, fourier, coefficients)
    commands = _commands(predictor, series, gain)[60:]  # the smoothing settled
    target = series[fourier.history :][60:]
    measured = np.mean(np.abs(target - commands)[:, interior] ** 2)
    assert math.sqrt(measured) == pytest.approx(math.sqrt(stated), rel=0.03)
    persistence = np.mean(np.abs(series[1:] - series[:-1]) ** 2)
    assert stated < persistence / below_persistence


def test_the_noise_the_model_passes_is_what_its_coefficients_pass_of_white_noise():
    """Measured 0.7% apart."""
    grid, fourier = _fourier(_model(slope_noise=20.0))
    coefficients = fourier.learned("turbulence", "aliasing", "noise")
    stated = grid.integrate(fourier.left(coefficients, "noise"))
    noise, period = _series(grid, fourier, 200, seed=2, moving=False)
    predictor, positions, interior = _predictor(period, fourier.history)
    _set(predictor, positions, fourier, coefficients)
    passed = np.mean(np.abs(_commands(predictor, noise, 1.0))[:, interior] ** 2)
    assert math.sqrt(passed) == pytest.approx(math.sqrt(stated), rel=0.03)


def test_psisims_fit_on_finite_telemetry_comes_to_the_models_optimum_from_above():
    """The model is the long-telemetry limit: each actuator's own least squares on a window
    does worse (measured 1.22x the model's RMS on 500 frames at 4 frames of history, 1.06x on
    1000), and it cannot do better than the expected optimum but by the test frames'
    chance."""
    grid, fourier = _fourier(_model())
    optimum = math.sqrt(grid.integrate(fourier.residual("turbulence")))
    series, period = _series(grid, fourier, 600, seed=3)
    predictor, _, interior = _predictor(period, fourier.history)
    predictor.fit(series[:500].real)
    commands = _commands(predictor, series[500:], 1.0)
    target = series[500 + fourier.history :]
    fitted = math.sqrt(np.mean(np.abs((target - commands).real)[:, interior] ** 2) * 2)
    persistence = math.sqrt(np.mean(np.abs(series[1:] - series[:-1]) ** 2))
    assert 0.95 * optimum < fitted < persistence


def test_the_commands_noise_correlation_is_the_mean_of_the_smoothings_square():
    predictor = LocalPredictorModel(1.0, 5, 1e-4, gain=0.3)
    omega = (np.arange(4096) + 0.5) / 4096 * 2 * np.pi
    smoothing = np.abs(predictor.smoothing(omega)) ** 2
    lags = np.arange(5)
    numeric = np.array([[np.mean(smoothing * np.cos(omega * (n - m))) for m in lags] for n in lags])
    assert predictor.noise_correlation() == pytest.approx(numeric, abs=1e-9)
