"""What every engine shares: the configuration, the pupil, the DM, the turbulence and other errors,
the loop of a step, and the state a checkpoint keeps.

Every 1 ms step (paper section 3.1): advance the turbulence; form the residual wavefront
(turbulence + non-atmospheric errors + vibrations - the mirrors) at the WFS wavelength; take a
modulated-pyramid frame with photon noise; compute the slopes (the sensor's estimator) and their
means; let each controller of ``Engine.controllers`` take them (`psisim.control.controllers`: the
paper's integrator on the DM, A(t+1) = A(t) - g RM s(t), the command acting ``delay_frames``
frames later; with a ``[tip_tilt]`` loop, an integrator on a tip/tilt mirror reading the slopes'
means or a separate centroid sensor, which runs its own faster frames in between, and the DM's
reconstructor then leaves tip/tilt to it); and at the science
wavelength take the non-coronagraphic PSF (whose peak is the Strehl ratio) and the coronagraphic
image. Engines differ only in how they compute the DM surface, the WFS frames and the science
images (`surface`, `frames`, `psf`, `coronagraphic`). A step can be timed stage by stage with a
`StageTimer`.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections import defaultdict
from contextlib import contextmanager, nullcontext

import numpy as np

from psidesign.errors import DesignError
from psisim.config import SimulationConfig, available_memory_bytes
from psisim.control.calibration import CalibrationStore, calibrate, push_pull_columns
from psisim.control.controllers import Integrator
from psisim.disturbances.aberrations import Aberrations
from psisim.disturbances.atmosphere import Atmosphere, remove_modes
from psisim.disturbances.vibrations import Vibrations
from psisim.optics import pupils
from psisim.optics.deformable_mirror import make_deformable_mirror
from psisim.wavefront_sensing.centroid import CentroidSensor
from psisim.wavefront_sensing.pyramid import PyramidEstimator

STAGES = ("atmosphere", "dm", "wfs", "reconstruct", "psf", "coronagraph")


class StageTimer:
    """Wall time spent in each stage of a step, accumulated over calls (for benchmarks)."""

    def __init__(self):
        self.seconds = defaultdict(list)

    @contextmanager
    def __call__(self, stage: str):
        start = time.perf_counter()
        yield
        self.seconds[stage].append(time.perf_counter() - start)


#: Milliarcseconds per radian.
RAD_TO_MAS = 180 / math.pi * 3600e3


def _gradient(mode: np.ndarray, coordinate: np.ndarray, weights: np.ndarray) -> float:
    """The weighted least-squares slope of ``mode`` along ``coordinate`` [per m]."""
    centred = coordinate - np.sum(weights * coordinate) / np.sum(weights)
    return float(np.sum(weights * mode * centred) / np.sum(weights * centred**2))


@contextmanager
def _untimed(stage: str):
    yield


def engine_class(name: str):
    """The engine called ``name``: ``fast`` (`psisim.engines.fast.FastEngine`) or ``reference``."""
    if name == "reference":
        from psisim.engines.reference import ReferenceEngine

        return ReferenceEngine
    if name == "fast":
        from psisim.engines.fast import FastEngine

        return FastEngine
    raise ValueError(f"unknown engine {name!r}")


class Engine:
    """Base of the simulation engines.

    The wavefront sensor is its optics and its estimator (HCIPy's WavefrontSensorOptics /
    WavefrontSensorEstimator split): every engine shares the estimator, ``self.estimator`` (a
    `psisim.wavefront_sensing.pyramid.PyramidEstimator`: frame -> slopes), and makes the frames
    its own way. Subclasses set the sensor's optics ``self.wfs`` and ``self.camera`` in
    `_build_optics`, and implement `frames` (the sensor's optics: wavefronts -> detector frames),
    `psf` and `coronagraphic`; the DM surface is the sparse influence functions times the
    actuators unless `surface` is overridden.

    ``calibrated=False`` skips the calibration and uses a zero reconstructor of the right shape:
    the loop then does not correct anything, and is only good for timing a step.
    """

    name = "engine"
    calibration_batch = 1
    #: How the interaction matrix is measured (see `interaction_columns`).
    interaction_method = "push-pull"

    reconstructor_dtype = np.float64

    def __init__(
        self,
        config: SimulationConfig,
        store: CalibrationStore | None,
        progress=None,
        calibrated: bool = True,
    ):
        self.check_memory(config)
        self.config = config
        self.pupil_grid = pupils.make_pupil_grid(config)
        self.aperture = pupils.telescope_aperture(config, self.pupil_grid)
        weights = np.asarray(self.aperture, dtype=float)
        self._weights = weights / weights.sum()
        self._modes = pupils.tip_tilt_basis(self.pupil_grid, self._weights)
        #: The wavefront's tilt on the sky [mas] per coefficient [m] of the tip and tilt modes:
        #: each mode's slope across the pupil (its least-squares gradient along x or y).
        self._mas_per_tip_tilt = np.array(
            [
                _gradient(mode, coordinate, self._weights) * RAD_TO_MAS
                for mode, coordinate in zip(
                    self._modes[1:], (self.pupil_grid.x, self.pupil_grid.y), strict=True
                )
            ]
        )
        self.deformable_mirror = make_deformable_mirror(config, self.pupil_grid, self.aperture)
        self.influence = self.deformable_mirror.influence_functions.transformation_matrix.tocsr()
        self.estimator = PyramidEstimator(config)
        self._build_optics()
        self.calibration_key = self.calibration_key_of(config)
        if calibrated:
            matrix, self.estimator.reference_slopes, self.calibration_reused = calibrate(
                self.interaction_columns,
                self.flat_slopes,
                self.actuator_count,
                config.rcond,
                store,
                f"{self.name}-{self.calibration_key}",
                batches=self.calibration_batches,
                inverse=self.inverse,
                progress=progress,
            )
        else:  # for timing only: a reconstructor of the right shape, all zeros
            self.estimator.reference_slopes = self.flat_slopes()
            shape = (self.actuator_count, self.estimator.reference_slopes.size)
            matrix = np.empty(shape, self.reconstructor_dtype)
            matrix.fill(0)  # written, so its memory is real (np.zeros maps it lazily)
            self.calibration_reused = False
        if config.tip_tilt_gain > 0:
            self._leave_tip_tilt(matrix)
        self.reconstructor = self.loop_reconstructor(matrix)
        #: The loop's controllers, run in turn every step: the paper's integrator on the DM,
        #: reading the slopes (their means removed), and with a ``[tip_tilt]`` loop an
        #: integrator on the tip/tilt mirror reading the two means.
        slopes = self.estimator.measurements
        self.controllers = [
            Integrator(
                self.reconstructor,
                config.gain,
                config.delay_frames,
                self.surface,
                self.reconstructor_dtype,
                selection=slice(0, slopes),
            )
        ]
        # One stream each: the layers, the photon noise, the aberrations, the vibrations, the
        # separate tip/tilt sensor's noise (spawned children depend only on their index: adding
        # a stream leaves the others as they were).
        layers = len(config.layers)
        seeds = np.random.SeedSequence(config.seed).spawn(layers + 4)
        #: The separate tip/tilt sensor (``[tip_tilt] sensor = "separate"``), or None.
        self.centroid = None
        if config.tip_tilt_gain > 0:
            if config.tip_tilt_sensor == "separate":
                self.centroid = CentroidSensor(
                    config.tip_tilt_wavelength,
                    config.tip_tilt_photons,
                    config.diameter,
                    np.random.default_rng(seeds[layers + 3]),
                )
                # Its reading (the last two measurements) is the residual's angle on the sky:
                # the mirror's surface coefficients that take it out, the wavefront twice them.
                reconstructor = np.diag(RAD_TO_MAS / (2 * self._mas_per_tip_tilt))
                selection = slice(-2, None)
            else:
                reconstructor = self.tip_tilt_reconstructor()
                selection = slice(slopes, slopes + 2)
            self.controllers.append(
                Integrator(
                    reconstructor,
                    config.tip_tilt_gain,
                    config.tip_tilt_delay_frames,
                    self.tip_tilt_surface,
                    selection=selection,
                )
            )
        self.atmosphere = self._make_atmosphere(seeds[:layers])
        segments = (
            pupils.segment_matrix(config, self.pupil_grid)
            if (config.segment_piston_rms > 0)
            else None
        )
        self.aberrations = Aberrations(
            config,
            self.pupil_grid,
            self.aperture,
            segments,
            np.random.default_rng(seeds[layers + 1]),
        )
        self.noise_rng = np.random.default_rng(seeds[layers])
        self.vibrations = Vibrations(config, np.random.default_rng(seeds[layers + 2]))
        self.photon_noise = True
        #: What the WFS is shown of a step's wavefront, ``sensed(opd, turbulence)`` (None: all of
        #: it); the error breakdown's variants set it (`psisim.studies.breakdown`).
        self.sensed = None
        self.step_index = 0

    @staticmethod
    def estimate_memory_bytes(config: SimulationConfig) -> int:
        raise NotImplementedError

    @classmethod
    def interaction_of(cls, config: SimulationConfig) -> str:
        """How this engine measures the interaction matrix of ``config``."""
        return cls.interaction_method

    @classmethod
    def calibration_key_of(cls, config: SimulationConfig) -> str:
        """`SimulationConfig.calibration_key` with this engine's way of measuring."""
        return dataclasses.replace(config, interaction=cls.interaction_of(config)).calibration_key

    @classmethod
    def store_key(cls, config: SimulationConfig) -> str:
        """The key of ``config``'s calibration products in a `CalibrationStore` (an instance
        may name itself otherwise: see `psisim.engines.reference.ReferenceEngine`)."""
        return f"{cls.name}-{cls.calibration_key_of(config)}"

    @classmethod
    def check_memory(cls, config: SimulationConfig) -> None:
        """Refuse a configuration whose estimated memory exceeds what this machine has."""
        needed, available = cls.estimate_memory_bytes(config), available_memory_bytes()
        if needed > 0.9 * available:
            gib = 1024**3
            raise DesignError(
                f"{config.system}: the {cls.name} engine needs an estimated {needed / gib:.1f} GiB "
                f"({config.actuators_across} actuators, {config.pupil_px} px pupils), more than "
                f"the {available / gib:.1f} GiB of this machine"
            )

    # --- what engines provide -----------------------------------------------------------------

    def _build_optics(self) -> None:
        raise NotImplementedError

    inverse = None  # the Tikhonov inverse; None: hcipy.inverse_tikhonov

    def _make_atmosphere(self, seeds) -> Atmosphere:
        return Atmosphere(self.config, self.pupil_grid, self._modes, self._weights, seeds)

    def frames(self, opd: np.ndarray) -> np.ndarray:
        """Noiseless WFS images for pupil wavefront errors [m], shape (B, px) -> (B, detector)."""
        raise NotImplementedError

    def psf(self, opd: np.ndarray) -> np.ndarray:
        """Non-coronagraphic image (flat, in units of the unaberrated PSF peak)."""
        raise NotImplementedError

    def coronagraphic(self, opd: np.ndarray) -> np.ndarray:
        """Image through the vortex and the Lyot stop (flat, same units)."""
        raise NotImplementedError

    # --- shared ---------------------------------------------------------------------------------

    @property
    def actuator_count(self) -> int:
        return self.deformable_mirror.num_actuators

    def calibration_frames(self, actuators: np.ndarray) -> np.ndarray:
        """WFS frames of DM shapes alone (the DM reflects: twice its surface)."""
        return self.frames(np.array([2 * self.surface(a) for a in actuators]))

    def flat_slopes(self) -> np.ndarray:
        """Raw slopes of a flat wavefront (the reference the loop subtracts)."""
        return self.estimator.raw_slopes(
            self.calibration_frames(np.zeros((1, self.actuator_count)))[0]
        )

    def calibration_batches(self) -> list[np.ndarray]:
        """Actuator indices measured together, ``calibration_batch`` at a time."""
        count, size = self.actuator_count, self.calibration_batch
        return [np.arange(start, min(start + size, count)) for start in range(0, count, size)]

    def interaction_columns(self, indices: np.ndarray) -> np.ndarray:
        """Interaction-matrix columns of actuators, (slopes, len(indices)), by push-pull."""
        probe = self.config.probe_fraction * self.config.wfs_wavelength
        return push_pull_columns(
            self.calibration_frames, self.estimator.raw_slopes, indices, self.actuator_count, probe
        )

    def stepping(self):
        """The context the loop's steps run in (nothing here; see `FastEngine.stepping`)."""
        return nullcontext()

    def loop_reconstructor(self, matrix: np.ndarray):
        """The reconstructor as the loop reads it (the calibrated matrix, here as it is)."""
        return matrix

    def surface(self, actuators: np.ndarray) -> np.ndarray:
        """DM surface [m] for actuator strokes [m]."""
        return self.influence @ actuators

    def tip_tilt_surface(self, commands: np.ndarray) -> np.ndarray:
        """The tip/tilt mirror's surface [m] for its two commands: the RMS [m] over the pupil of
        its tip and of its tilt (the modes are orthonormal over the normalised aperture)."""
        return commands @ self._modes[1:]

    def _leave_tip_tilt(self, matrix: np.ndarray, rows: int = 512) -> None:
        """Make the DM's reconstructor leave tip and tilt to the tip/tilt mirror, in place: from
        every command it gives, take out the actuator pattern of tip and tilt, so that the DM's
        surface has none. With M the tip/tilt coefficients of each actuator's surface (2 x
        actuators) and A = M^T (M M^T)^-1 (the patterns, each actuator in proportion to the
        mode under it: M A = 1), the reconstructor becomes (1 - A M) R, and M (1 - A M) = 0.
        Otherwise the two loops would both correct tip/tilt, the DM through the uneven slope
        response at the pupil's edge."""
        overlap = (self.influence.T @ (self._weights[:, None] * self._modes[1:].T)).T
        patterns = overlap.T @ np.linalg.inv(overlap @ overlap.T)
        tip_tilt_of_commands = overlap @ matrix  # (2, slopes)
        for start in range(0, matrix.shape[0], rows):
            block = slice(start, start + rows)
            matrix[block] -= (patterns[block] @ tip_tilt_of_commands).astype(matrix.dtype)

    def tip_tilt_reconstructor(self) -> np.ndarray:
        """The 2 x 2 inverse of the slopes' means' response to the tip/tilt mirror, by push-pull
        of ``probe_fraction`` of the WFS wavelength RMS on each axis (noiseless frames)."""
        probe = self.config.probe_fraction * self.config.wfs_wavelength
        columns = []
        for axis in range(2):
            commands = np.zeros((2, 2))
            commands[:, axis] = (probe, -probe)
            frames = self.frames(np.array([2 * self.tip_tilt_surface(c) for c in commands]))
            plus, minus = (self.estimator.slopes_and_means(f)[-2:] for f in frames)
            columns.append((plus - minus) / (2 * probe))
        return np.linalg.inv(np.array(columns).T)

    def vibration_wavefront(self, time: float) -> np.ndarray:
        """The vibrations' tip/tilt at ``time`` as a wavefront [m]: the tip and tilt modes with
        the coefficients that tilt the image by their angles on the sky."""
        angles_mas = self.vibrations.tip_tilt(time) * RAD_TO_MAS
        return (angles_mas / self._mas_per_tip_tilt) @ self._modes[1:]

    def _tip_tilt_mas(self, opd: np.ndarray) -> np.ndarray:
        """The tip and tilt of a wavefront [m] as angles on the sky [mas]."""
        return (self._modes[1:] @ (self._weights * opd)) * self._mas_per_tip_tilt

    def _tip_tilt_substeps(self, error: np.ndarray, now: float) -> None:
        """The separate tip/tilt loop's own frames between the last WFS frame and this one (its
        frame at this one's time is read with the WFS's): the vibrations at each of their times,
        the rest of the wavefront's tip/tilt held at this frame's (it moves little in a frame;
        the DM has none)."""
        rate, loop = self.config.tip_tilt_rate, self.controllers[-1]
        held = self._tip_tilt_mas(error) / RAD_TO_MAS
        for index in range(1, rate):
            time = now - (rate - index) / (rate * self.config.frame_rate)
            # The mirror's wavefront is twice its surface, whose mode coefficients are the commands.
            mirror = 2 * loop.commands * self._mas_per_tip_tilt / RAD_TO_MAS
            angles = held + mirror + (self.vibrations.tip_tilt(time) if self.vibrations else 0)
            loop.measure(self.centroid.measure(angles, self.photon_noise))
            loop.advance()

    def step(self, timer=_untimed) -> dict:
        """One loop step; returns the telemetry and the science images of the frame."""
        config = self.config
        self.step_index += 1
        now = self.step_index / config.frame_rate
        with timer("atmosphere"):
            self.atmosphere.evolve_until(now)
            # The turbulence as a wavefront error [m]: phase at 1 m wavelength is 2 pi x OPD.
            turbulence = self.atmosphere.phase(1.0) / (2 * np.pi)
            error = turbulence + self.aberrations.wavefront(now)
            if self.centroid is not None and config.tip_tilt_rate > 1:
                self._tip_tilt_substeps(error, now)
            if self.vibrations:
                error = error + self.vibration_wavefront(now)
        with timer("dm"):
            opd = error + sum(controller.wavefront() for controller in self.controllers)
        tip_tilt_mas = self._tip_tilt_mas(opd)
        with timer("wfs"):
            sensed = opd if self.sensed is None else self.sensed(opd, turbulence)
            image = self.frames(sensed[None, :])[0]
            rng = self.noise_rng if self.photon_noise else None
            measurements = self.estimator.slopes_and_means(image, rng)
            slopes = measurements[: self.estimator.measurements]
            if self.centroid is not None:
                reading = self.centroid.measure(tip_tilt_mas / RAD_TO_MAS, self.photon_noise)
                measurements = np.concatenate([measurements, reading])
        with timer("reconstruct"):
            for controller in self.controllers:
                controller.measure(measurements)
        with timer("psf"):
            psf = self.psf(opd)
        with timer("coronagraph"):
            coronagraphic = self.coronagraphic(opd)
        residual = remove_modes(opd, self._modes[:1], self._weights)
        wfe = math.sqrt(float(np.sum(self._weights * residual**2)))
        for controller in self.controllers:
            controller.advance()
        return {
            "time_s": now,
            "strehl": float(np.max(psf)),
            "wfe_nm": wfe * 1e9,
            "slopes_rms": float(np.sqrt(np.mean(slopes**2))),
            "tip_mas": float(tip_tilt_mas[0]),
            "tilt_mas": float(tip_tilt_mas[1]),
            "slopes": slopes,
            "psf": psf,
            "coronagraph": coronagraphic,
        }

    def skip_to(self, step_index: int) -> None:
        """Go to ``step_index`` without the optics, the DM left as it is (flat in a new engine):
        the turbulence moved there (frozen flow: the layers only move, extruding as they go) and
        the non-atmospheric errors drawn as a run that had stepped there would have drawn them.
        The next `step` is step ``step_index + 1``. For segmented runs
        (`psisim.studies.segments`)."""
        for index in range(self.step_index + 1, step_index + 1):
            self.aberrations.wavefront(index / self.config.frame_rate)
        self.atmosphere.evolve_until(step_index / self.config.frame_rate)
        self.step_index = step_index

    def state(self) -> dict:
        """The evolving state (for checkpoints): everything a resumed run needs."""
        return {
            "step_index": self.step_index,
            "controllers": [controller.state() for controller in self.controllers],
            "atmosphere": self.atmosphere.state(),
            "aberrations": self.aberrations.state(),
            "noise_rng": self.noise_rng,
        } | ({} if self.centroid is None else {"tip_tilt_noise_rng": self.centroid.rng})

    def restore(self, state: dict) -> None:
        self.step_index = state["step_index"]
        if "controllers" not in state:  # checkpoints of the one integrator, before the list
            state = state | {
                "controllers": [{"commands": state["actuators"], "pending": state["pending"]}]
            }
        for controller, kept in zip(self.controllers, state["controllers"], strict=True):
            controller.restore(kept)
        self.atmosphere.restore(state["atmosphere"])
        self.aberrations.restore(state["aberrations"])
        self.noise_rng = state["noise_rng"]
        if self.centroid is not None:
            self.centroid.rng = state["tip_tilt_noise_rng"]
