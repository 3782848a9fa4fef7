"""The reference engine: the paper's closed loop assembled from stock HCIPy components.

HCIPy's DeformableMirror (its surface), its modulated pyramid with the default tilted-input
modulation, its Fraunhofer propagators and vortex coronagraph, complex128 throughout, one poke at a
time in the calibration and HCIPy's SVD-based `inverse_tikhonov`. The loop is every engine's
(`psisim.engines.assembly.assemble`). This engine is the ground truth for faster engines: it is
written to be right and readable.
"""

from __future__ import annotations

import math

from psisim.config import SimulationConfig
from psisim.disturbances.atmosphere import Atmosphere
from psisim.engines.assembly import EngineKind, Parts, PushPull, pupil_of
from psisim.optics.deformable_mirror import StockMirror, make_deformable_mirror
from psisim.optics.science_camera import ScienceCamera
from psisim.wavefront_sensing.pyramid import PyramidEstimator, PyramidOptics

NAME = "reference"


def estimate_memory_bytes(config: SimulationConfig) -> int:
    """A conservative estimate of the peak memory of the reference engine, calibration included.

    Dominated for large systems by the dense interaction matrix, its SVD (U, S, Vt and LAPACK's
    workspace) and the reconstructor, all float64: with n_s slopes and n_a actuators about
    8 (3 n_s n_a + 2 n_a^2) bytes.
    """
    slopes, actuators = config.matrix_shape_estimate
    dense = 8 * (3 * slopes * actuators + 2 * actuators**2)
    pitch_px = config.pixels_per_actuator
    influence = actuators * math.pi * (3 * pitch_px) ** 2 * 12  # sparse, value + index
    detector = (2 * config.pupil_separation_px * config.optics_oversampling) ** 2
    pyramid = 16 * (config.modulation_steps + 4) * (detector + (3 * config.optics_px) ** 2)
    return int(dense + influence + pyramid + 512 * 1024**2)  # plus the interpreter and HCIPy


def parts(config: SimulationConfig, fast_modulation_method: bool = False) -> Parts:
    """The reference engine's parts of ``config``: HCIPy's DM surface, its pyramid optics
    (``fast_modulation_method``: its shifted-pyramid modulation instead of tilted inputs, the
    modulation the fast engine computes, for comparing the two engines one to one; calibrated
    on its own), its propagators and vortex; push-pull pokes one at a time, HCIPy's SVD-based
    Tikhonov inverse."""
    grid, aperture, modes = pupil_of(config)
    mirror = StockMirror(make_deformable_mirror(config, grid, aperture))
    method = "shifted" if fast_modulation_method else "tilted"
    probe = config.probe_fraction * config.wfs_wavelength
    return Parts(
        name="reference-shifted" if fast_modulation_method else NAME,
        grid=grid,
        aperture=aperture,
        modes=modes,
        mirror=mirror,
        optics=PyramidOptics.of(config, grid, aperture, method),
        estimator=PyramidEstimator.of(config),
        camera=ScienceCamera.of(config, grid, aperture),
        atmosphere=Atmosphere,
        calibrator=lambda frames, estimator: PushPull(
            frames, estimator.raw_slopes, mirror.actuator_count, probe
        ),
    )


KIND = EngineKind(NAME, estimate_memory_bytes, lambda config: "push-pull", parts)
#: The reference engine's loop of a configuration (`EngineKind.build`;
#: ``fast_modulation_method=True`` chooses HCIPy's shifted-pyramid modulation).
build = KIND.build
