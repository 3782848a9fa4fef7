"""The tip/tilt mirror: a flat mirror tilted about two axes, its commands the RMS [m] over the
pupil of its surface's tip and of its tilt (`psisim.optics.pupil_modes.PupilModes`)."""

from __future__ import annotations

import numpy as np

from psisim.optics.pupil_modes import RAD_TO_MAS, PupilModes


class TipTiltMirror:
    """Surface and image motion of a tip/tilt mirror's commands (the modes are orthonormal over
    the normalised aperture, so a command is its mode's RMS)."""

    def __init__(self, modes: PupilModes):
        self.modes = modes

    def surface(self, commands: np.ndarray) -> np.ndarray:
        """The mirror's surface [m] for its two commands [m]."""
        return commands @ self.modes.tip_tilt

    def angles(self, commands: np.ndarray) -> np.ndarray:
        """The image's tilt on the sky [rad] from the mirror at ``commands``: its wavefront is
        twice its surface, whose mode coefficients are the commands."""
        return 2 * commands * self.modes.mas_per_coefficient / RAD_TO_MAS
