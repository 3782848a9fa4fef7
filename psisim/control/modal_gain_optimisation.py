"""Each mode's integrator gain optimised from the loop's own telemetry (Gendron & Lena 1994,
A&A 291, 337: the optimised modal gain integrator).

In closed loop, mode i's measurement is m_i(t) = a_i(t) + c_i(t) + n_i(t): the turbulence's
coefficient a_i, the DM's c_i acting during the frame (in the same units: the commands that
would make it) and the measurement noise. Their difference is the pseudo-open-loop sequence
p_i(t) = m_i(t) - c_i(t) = a_i(t) + n_i(t), which does not depend on the gain the loop ran with.
An integrator of gain g leaves of it the rejection |E(f, g)|^2 (`psidesign.budget.control_loop`,
the budget's and the simulation's one transfer function), so that the measurement it would read,
residual plus noise, has the variance J(g) = integral |E(f, g)|^2 P_p(f) df over the band; the
noise at frame t is independent of the residual at t (that depends only on earlier noise), so
minimising J minimises the residual's variance plus a constant. Gendron & Lena minimise this J
per mode over the gain; here over `GAINS`, with P_p Welch's periodogram of p_i.

The sensor's optical gain (below 1 in a modulated pyramid at a non-zero residual) makes m_i
read a_i + c_i short; the p_i then holds a part of c_i, and the gain found is the optimal loop
gain of what the sensor reads (Gendron & Lena's own setting; the pyramid's modal optical gains:
Korkiakoski, Verinaud & Le Louarn 2008, Applied Optics 47, 79).
"""

from __future__ import annotations

import numpy as np
import scipy.signal

from psidesign.budget.control_loop import rejection

#: The gains searched: up to 0.8, a gain margin of 2.5 at one frame of delay (the integrator is
#: unstable from 2 there), in steps of 0.01.
GAINS = np.round(np.arange(0.01, 0.8001, 0.01), 2)


def pseudo_open_loop(measured: np.ndarray, commands: np.ndarray) -> np.ndarray:
    """The modes' pseudo-open-loop sequences p = m - c, shape (frames, modes)."""
    return np.asarray(measured, float) - np.asarray(commands, float)


def optimal_gains(
    pseudo_open_loop: np.ndarray,
    frame_rate: float,
    delay_frames: int,
    gains: np.ndarray = GAINS,
    segment: int = 256,
) -> tuple[np.ndarray, np.ndarray]:
    """Each mode's gain that minimises its closed-loop measurement variance (see the module
    docstring).

    Parameters
    ----------
    pseudo_open_loop : ndarray, (frames, modes)
        `pseudo_open_loop` sequences, at least ``segment`` frames.
    frame_rate : float
        [Hz].
    delay_frames : int
        The loop's delay (frames between a measurement and its command acting).
    gains : ndarray
        The gains searched (stable ones only: `GAINS`).
    segment : int
        Welch's segment length [frames].

    Returns
    -------
    gains : ndarray, (modes,)
    variances : ndarray, (modes,)
        Each mode's closed-loop measurement variance J at its gain [its units squared].
    """
    sequences = np.asarray(pseudo_open_loop, float)
    if sequences.shape[0] < segment:
        raise ValueError(f"{sequences.shape[0]} frames of telemetry: need at least {segment}")
    frequency, power = scipy.signal.welch(
        sequences, fs=frame_rate, nperseg=segment, axis=0, detrend="constant"
    )
    # Welch's one-sided periodogram; frequency 0 is where E vanishes and the mean was removed.
    transfer = np.array([rejection(frequency, frame_rate, g, delay_frames) for g in gains])
    step = frequency[1] - frequency[0]
    costs = transfer @ power * step  # (gains, modes)
    best = np.argmin(costs, axis=0)
    return np.asarray(gains)[best], costs[best, np.arange(costs.shape[1])]
