"""The DM integrator's leak (`psisim.control.controllers.Integrator`, ``[loop] leak``).

With one frame of delay and a mode the loop reads with response r (1: as calibrated), the
commands obey c(t+1) = (1 - l) c(t) - g (r c(t) + d): a fixed point c = -g d / (l + g r) and a
pole 1 - l - g r. So a mode read with a slightly wrong sign (r < 0) runs away without the leak and
is held with one larger than -g r, and a static disturbance keeps the share l / (l + g r).
"""

from __future__ import annotations

import numpy as np
import pytest

from psisim.control.controllers import Integrator


def _closed(response: float, disturbance: float, gain: float, leak: float, steps: int):
    """A one-mode loop (unit reconstructor) of ``steps`` frames; the residual each frame."""
    loop = Integrator(np.eye(1), gain, 1, lambda commands: commands, leak=leak)
    residuals = []
    for _ in range(steps):
        residual = disturbance + response * loop.commands[0]
        residuals.append(residual)
        loop.measure({"pyramid": np.array([residual])})
        loop.advance()
    return np.array(residuals)


def test_a_leak_leaves_its_analytic_share_of_a_static_disturbance():
    gain, leak = 0.5, 0.02
    residual = _closed(1.0, 1.0, gain, leak, 2000)[-1]
    assert residual == pytest.approx(leak / (leak + gain), rel=1e-6)
    assert abs(_closed(1.0, 1.0, gain, 0.0, 2000)[-1]) < 1e-9  # a pure integrator: none


def test_a_leak_holds_a_mode_read_with_a_slightly_wrong_sign_that_a_pure_integrator_loses():
    gain, response = 0.5, -0.004  # pole 1.002 without the leak, 0.997 with 0.005
    lost = _closed(response, 1e-3, gain, 0.0, 3000)
    held = _closed(response, 1e-3, gain, 0.005, 3000)
    assert abs(lost[-1]) > 100 * abs(lost[0])
    fixed_point = 1e-3 * 0.005 / (0.005 + gain * response)  # the residual it settles on
    assert held[-1] == pytest.approx(fixed_point, rel=1e-3)  # pole 0.997: e^-9 after 3000


def test_a_leak_outside_zero_to_one_is_refused():
    for leak in (-0.1, 1.0):
        with pytest.raises(ValueError, match="leak"):
            Integrator(np.eye(1), 0.5, 1, lambda commands: commands, leak=leak)
