"""A simulation run and its folder: configuration, checkpoints, telemetry and images.

The folder holds

- ``run.json``: the resolved configuration, its hash, the seed, software versions, wall time and
  status (``interrupted`` until the run has written all its products, then ``complete``), the
  loop's health (`loop_health`: whether the residual diverged) and, for runs started from a
  definition, the system and scenario as used (``definition``,
  `psisim.config.recorded_definition`);
- ``telemetry.ecsv``: one row per step (``time_s``, ``strehl`` at the science wavelength,
  ``wfe_nm`` residual RMS in the pupil, ``slopes_rms``, ``tip_mas`` and ``tilt_mas`` the residual
  tip and tilt on the sky, and where the residual lives: its RMS in the subspaces and regions of
  `psisim.optics.residual_subspaces.COLUMNS`, the petal modes' ``petal_nm`` among them);
- ``residual_maps.fits``: the residual's temporal RMS about its mean at each pupil pixel
  (primary) and its temporal mean (``MEAN``), and each DM actuator's RMS and peak stroke
  (``STROKE_RMS``, ``STROKE_PEAK``) on the DM's square grid, all in nm;
- ``modal_gains.ecsv``, with ``[control] modal_gains = "optimised"``: each DM eigenmode's
  optimised gain, its pseudo-open-loop RMS and its closed-loop measurement RMS at that gain (nm
  of wavefront; `psisim.control.modal_gain_optimisation`);
- ``psf.fits`` and ``coronagraph.fits``: one plane per simulated second (the sum of that second's
  frames; a last, shorter plane when the duration is not a whole number of seconds), in units of
  the peak of the unaberrated PSF per frame, with the unaberrated PSF in an extension;
- ``snapshot.fits``: the last frame as it was (coronagraphic image, PSF, and the measured x and y
  slopes as pupil maps);
- ``report/``: what the design report shows of the run (`psisim.products.report_section`);
- ``checkpoint.pkl``: the state at the last checkpoint, removed once the run is complete.

Every file is written atomically, so a run killed at any moment leaves either the previous or the
new version of each file; ``--resume`` continues from the checkpoint and gives the same products
as an uninterrupted run with the same seed.
"""

from __future__ import annotations

import contextlib
import datetime
import json
import math
import os
import pickle
import platform
import signal
import sys
import threading
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import astropy
import hcipy
import numpy as np
from astropy.io import fits
from astropy.table import Table
from astropy.utils.exceptions import AstropyWarning

import psidesign
from psidesign.errors import DesignError
from psidesign.files import writable_folder, write_atomically
from psisim.config import SimulationConfig, config_from_dict
from psisim.optics import residual_subspaces
from psisim.optics.deformable_mirror import actuator_cells, actuator_map
from psisim.products.report_section import write_report_section

RUN_FILE, CHECKPOINT_FILE = "run.json", "checkpoint.pkl"
TELEMETRY_COLUMNS = (
    "time_s",
    "strehl",
    "wfe_nm",
    "slopes_rms",
    "tip_mas",
    "tilt_mas",
    *residual_subspaces.COLUMNS,
)


@contextlib.contextmanager
def held_interrupts():
    """Hold SIGINT (Ctrl-C) and SIGTERM (``kill``, a batch scheduler) until the step in progress
    and its telemetry are complete, so that the checkpoint taken then is consistent: a
    KeyboardInterrupt raised inside a step would leave the engine one step ahead of the
    telemetry. Yields a function that says whether one arrived. A process that a shell without job
    control started in the background ignores SIGINT; here it stops the run all the same. Only the
    main thread can take signals: elsewhere (a Dask worker's thread) nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield lambda: False
        return
    received = []
    previous = {number: signal.getsignal(number) for number in (signal.SIGINT, signal.SIGTERM)}
    for number in previous:
        signal.signal(number, lambda signum, frame: received.append(signum))
    try:
        yield lambda: bool(received)
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)


def software_versions() -> dict:
    """The versions a run is made with, as its record keeps them."""
    return {
        "psi-red-toolkit": psidesign.__version__,
        "hcipy": hcipy.__version__,
        "numpy": np.__version__,
        "astropy": astropy.__version__,
        "python": platform.python_version(),
    }


def machine_description() -> dict:
    """The machine a run steps on, for its record: processor, cores, memory, operating system."""
    processor = platform.processor()
    try:
        with open("/proc/cpuinfo") as handle:
            names = [
                line.split(":", 1)[1].strip() for line in handle if line.startswith("model name")
            ]
        processor = names[0] if names else processor
    except OSError:
        pass
    try:
        memory_gb = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 1024**3
    except (ValueError, OSError, AttributeError):
        memory_gb = None
    return {
        "processor": processor or "unknown",
        "cores": os.cpu_count(),
        "memory_gb": None if memory_gb is None else round(memory_gb, 1),
        "platform": platform.platform(),
    }


class Accumulator:
    """Telemetry rows and per-second sums of the science images."""

    def __init__(self, shape, steps_per_plane: int):
        self.steps_per_plane = steps_per_plane
        self.telemetry = {column: [] for column in TELEMETRY_COLUMNS}
        self.psf_planes, self.coronagraph_planes, self.plane_steps = [], [], []
        self._psf = np.zeros(shape)
        self._coronagraph = np.zeros(shape)
        self._steps = 0
        self.last = None  # the last frame's images and slopes
        self.maps = None  # ResidualMaps of the steps it saw, from the first frame with them

    def __setstate__(self, state: dict) -> None:
        """Unpickled (a checkpoint, a kept segment): a telemetry column added since it was
        written has its rows unknown (NaN), and the maps cover the steps from the resumption."""
        self.__dict__.update(state)
        self.__dict__.setdefault("maps", None)
        rows = len(self.telemetry["time_s"])
        for column in TELEMETRY_COLUMNS:
            self.telemetry.setdefault(column, [math.nan] * rows)

    def add(self, frame: dict) -> None:
        for column in TELEMETRY_COLUMNS:
            self.telemetry[column].append(frame.get(column, math.nan))
        if "residual" in frame:
            if self.maps is None:
                self.maps = residual_subspaces.ResidualMaps(
                    frame["pupil_weights"], np.size(frame["strokes"])
                )
            self.maps.add(frame["residual"], frame["strokes"])
        self.last = {key: frame[key] for key in ("time_s", "psf", "coronagraph", "slopes")}
        self._psf += np.asarray(frame["psf"]).reshape(self._psf.shape)
        self._coronagraph += np.asarray(frame["coronagraph"]).reshape(self._psf.shape)
        self._steps += 1
        if self._steps == self.steps_per_plane:
            self.close_plane()

    def close_plane(self) -> None:
        if self._steps:
            self.psf_planes.append(self._psf.copy())
            self.coronagraph_planes.append(self._coronagraph.copy())
            self.plane_steps.append(self._steps)
            self._psf[:] = 0
            self._coronagraph[:] = 0
            self._steps = 0


#: Where the modules whose objects a checkpoint holds lived before the packages (checkpoints
#: written before then still resume).
_MODULES_BEFORE_PACKAGES = {
    "psisim.run": "psisim.products.run",
    "psisim.atmosphere": "psisim.disturbances.atmosphere",
    "psisim.aberrations": "psisim.disturbances.aberrations",
}


class _CheckpointUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str):
        return super().find_class(_MODULES_BEFORE_PACKAGES.get(module, module), name)


#: The layout of a checkpoint's state: 1 (no ``version`` key) the engine's state before the
#: loop of components, 2 the `psisim.engines.loop.Loop`'s; both restore the same keys.
CHECKPOINT_VERSION = 2


def read_checkpoint(path: Path):
    """A checkpoint's or a finished segment's pickled state, written by this or an earlier
    version of the package layout; one of a later version than this package's is refused."""
    with Path(path).open("rb") as handle:
        state = _CheckpointUnpickler(handle).load()
    version = state.get("version", 1) if isinstance(state, dict) else 1
    if version > CHECKPOINT_VERSION:
        raise DesignError(
            f"{path}: a checkpoint of layout version {version}, newer than this psisim's "
            f"({CHECKPOINT_VERSION}); resume it with the psisim that wrote it"
        )
    return state


def _write_json(path: Path, document: dict) -> None:
    write_atomically(path, lambda tmp: tmp.write_text(json.dumps(document, indent=2)))


def _image_header(config: SimulationConfig, camera, kind: str) -> fits.Header:
    wavelength = config.science_wavelength
    pixel_lambda_d = camera.pixel_lambda_d
    header = fits.Header()
    header["OBJECT"] = (f"{config.system} {kind}", "what the data are")
    header["WAVELEN"] = (wavelength * 1e6, "science wavelength [um]")
    header["PIXLAMD"] = (pixel_lambda_d, "pixel scale [lambda/D]")
    header["PIXMAS"] = (pixel_lambda_d * wavelength / config.diameter * 206264806.2, "pixel [mas]")
    header["FRAMEDT"] = (1 / config.frame_rate, "duration of one frame [s]")
    header["BUNIT"] = ("peak of the unaberrated PSF per frame", "plane = sum of its frames")
    header["CONFHASH"] = (config.config_hash, "hash of the run configuration")
    header["SYSTEM"] = config.system
    header["SCENARIO"] = config.scenario
    header["SEED"] = config.seed
    for name, version in software_versions().items():
        header[f"HIERARCH VERSION {name.upper()}"] = version
    return header


def _write_snapshot(path: Path, last: dict, config, camera, slope_maps) -> None:
    """The last frame: coronagraphic image (primary), PSF and slope maps (extensions)."""
    shape = camera.shape
    header = _image_header(config, camera, "instantaneous coronagraphic image")
    header["TIME"] = (last["time_s"], "time of the frame since the start [s]")
    header["OFFPEAK"] = (
        float(np.max(camera.unaberrated_lyot_psf)),
        "off-axis source's peak (Lyot stop) [BUNIT]",
    )
    slopes_header = fits.Header()
    if config.wfs_signal == "slopes":
        what = ("x and y slopes (planes 0, 1)", "normalised intensity difference")
    else:
        what = ("each face's intensity (a plane each)", "normalised intensity")
    slopes_header["OBJECT"] = (what[0], "NaN outside the valid pupil")
    slopes_header["BUNIT"] = (what[1], "a flat wavefront's removed")
    slopes_header["TIME"] = header["TIME"]
    slopes_header["FACES"] = (config.pyramid_faces, "pyramid faces (pupil images) measured")
    hdus = fits.HDUList(
        [
            fits.PrimaryHDU(np.asarray(last["coronagraph"]).reshape(shape), header),
            fits.ImageHDU(
                np.asarray(last["psf"]).reshape(shape),
                _image_header(config, camera, "instantaneous PSF"),
                name="PSF",
            ),
            fits.ImageHDU(slope_maps(last["slopes"]), slopes_header, name="SLOPES"),
        ]
    )
    write_atomically(path, lambda tmp: hdus.writeto(tmp, output_verify="exception", overwrite=True))


def _write_maps(path: Path, maps, loop, config) -> None:
    """The residual's and the DM's maps of the run (`ResidualMaps`), in nm."""
    grid = loop.subspaces.grid
    pupil = tuple(grid.shape)
    across = config.actuators_across
    cells = actuator_cells(loop.deformable_mirror.influence, grid, across, config.diameter)
    outside = loop.modes.weights <= 0

    def pupil_map(values):  # NaN outside the aperture
        return np.where(outside, np.nan, values).reshape(pupil) * 1e9

    def header(what: str, unit: str = "nm") -> fits.Header:
        header = fits.Header()
        header["OBJECT"] = f"{config.system} {what}"
        header["BUNIT"] = unit
        header["NSTEPS"] = (maps.steps, "steps accumulated")
        header["CONFHASH"] = (config.config_hash, "hash of the run configuration")
        return header

    pixel = header("residual temporal RMS per pupil pixel")
    pixel["PIXSCALE"] = (float(grid.delta[0]), "pupil pixel [m]")
    stroke = header("DM stroke per actuator, NaN where none")
    stroke["PITCH"] = (config.diameter / across, "actuator pitch [m]")
    hdus = fits.HDUList(
        [
            fits.PrimaryHDU(pupil_map(np.sqrt(maps.residual_variance())), pixel),
            fits.ImageHDU(
                pupil_map(maps.residual_mean()),
                header("residual temporal mean per pupil pixel"),
                name="MEAN",
            ),
            fits.ImageHDU(
                actuator_map(maps.stroke_rms() * 1e9, cells, across), stroke, name="STROKE_RMS"
            ),
            fits.ImageHDU(
                actuator_map(maps.stroke_peak * 1e9, cells, across), stroke, name="STROKE_PEAK"
            ),
        ]
    )
    write_atomically(path, lambda tmp: hdus.writeto(tmp, output_verify="exception", overwrite=True))


def _write_cube(path: Path, planes, plane_steps, unaberrated, config, camera, kind) -> None:
    shape = camera.shape
    header = _image_header(config, camera, kind)
    header["EXPTIME"] = (config.steps_per_second / config.frame_rate, "exposure per plane [s]")
    primary = fits.PrimaryHDU(np.array(planes).reshape(len(planes), *shape), header)
    reference = fits.ImageHDU(
        np.asarray(unaberrated).reshape(shape),
        _image_header(config, camera, "unaberrated"),
        name="UNABERRATED",
    )
    frames = np.array(plane_steps)
    table = fits.BinTableHDU(
        Table(
            {
                "plane": np.arange(len(frames)),
                "frames": frames,
                "exposure_s": frames / config.frame_rate,
            }
        ),
        name="PLANES",
    )
    hdus = fits.HDUList([primary, reference, table])
    write_atomically(path, lambda tmp: hdus.writeto(tmp, output_verify="exception", overwrite=True))


#: A run's residual "rose" when its last tenth is more than this times its best tenth. The kept
#: runs that hold vary by at most 1.04 (results/: Keck II 594 s, tip/tilt 180 s); the Keck II
#: 18 s run at 1x optics that ran away at the pupil's edge was 282 nm against about 180 nm.
RISE_FACTOR = 1.3
#: ... and it diverged when the last tenth is more than this times the best.
DIVERGENCE_FACTOR = 2.0


def loop_health(wfe_nm) -> dict:
    """Mean residual WFE [nm] of the first, the best and the last tenth of a run, whether its
    residual rose (the last tenth over `RISE_FACTOR` times the best) and whether the loop
    diverged (over `DIVERGENCE_FACTOR` times). A converged loop holds its residual (the first
    tenth, with the convergence, is the worst); one whose residual grows, by a step or steadily,
    is integrating modes it cannot sense, and its images are not a prediction of anything."""
    wfe = np.asarray(wfe_nm, dtype=float)
    window = max(1, len(wfe) // 10)
    means = [float(np.mean(wfe[i : i + window])) for i in range(0, len(wfe) - window + 1, window)]
    return {
        "wfe_nm_first_tenth": means[0],
        "wfe_nm_best_tenth": min(means),
        "wfe_nm_last_tenth": means[-1],
        "rose": means[-1] > RISE_FACTOR * min(means),
        "diverged": means[-1] > DIVERGENCE_FACTOR * min(means),
    }


def loop_warning(loop: dict | None) -> str | None:
    """What a run's loop health (`loop_health`, as its record keeps it) warns of, or None: one
    text for the run's command line, its report section and the commands that read it. Records
    made before the rise was checked are judged from their tenths."""
    if not loop:
        return None
    best, last = loop["wfe_nm_best_tenth"], loop["wfe_nm_last_tenth"]
    tenths = f"{best:.0f} nm in its best tenth, {last:.0f} nm in its last"
    if loop.get("diverged"):
        return f"the loop diverged ({tenths}): its images and contrast are not predictions"
    if loop.get("rose", last > RISE_FACTOR * best):
        return (
            f"the residual rose during the run ({tenths}, {last / best:.2f}x; a loop that holds "
            f"stays within {RISE_FACTOR:g}x): its images mix two states of the loop"
        )
    return None


def tip_tilt_residual(telemetry: dict) -> dict:
    """RMS [mas] of the residual tip, tilt and both on the sky over a run's steps (NaN rows, from
    before the columns were kept, left out)."""
    tip, tilt = (np.asarray(telemetry.get(c, []), float) for c in ("tip_mas", "tilt_mas"))
    known = np.isfinite(tip) & np.isfinite(tilt)
    if not known.any():
        return {"tip": None, "tilt": None, "total": None}
    tip, tilt = tip[known], tilt[known]
    return {
        "tip": float(np.sqrt(np.mean(tip**2))),
        "tilt": float(np.sqrt(np.mean(tilt**2))),
        "total": float(np.sqrt(np.mean(tip**2 + tilt**2))),
    }


def read_product(path, what: str, read: Callable[[Path], object]):
    """``read(path)`` of one of a run's files; a missing, truncated or foreign one is refused in
    one line (`DesignError`), with astropy's warnings about it kept off the terminal."""
    path = Path(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AstropyWarning)
        try:
            return read(path)
        except FileNotFoundError:
            raise DesignError(
                f"{path.parent}: the run is incomplete ({path.name} is missing)"
            ) from None
        except (OSError, TypeError, ValueError, KeyError, IndexError) as error:
            raise DesignError(f"{path}: not a readable {what} ({error})") from None


def recorded_run(folder) -> tuple[dict, SimulationConfig]:
    """A folder's run record (`Run.record`) and the configuration it keeps; a folder without
    one, or whose record holds no configuration this version reads, is refused in one line."""
    folder = Path(folder)
    record = Run(folder).record  # an unreadable record is refused there
    if record is None:
        raise DesignError(f"{folder}: not a run folder (no {RUN_FILE})")
    try:
        return record, config_from_dict(record["config"])
    except (ValueError, KeyError, TypeError) as error:
        raise DesignError(f"{folder / RUN_FILE}: not a psisim run record ({error})") from None


def read_telemetry(folder) -> Table:
    """A run's ``telemetry.ecsv``; for a complete run, one row per step of its record, else
    refused (a file cut short can still parse)."""
    path = Path(folder) / "telemetry.ecsv"
    table = read_product(
        path, "telemetry table", lambda path: Table.read(path, format="ascii.ecsv")
    )
    record = Run(folder).record
    if record is not None and record.get("status") == "complete":
        config = record.get("config", {})
        expected = round(config.get("duration", 0) * config.get("frame_rate", 0))
        if len(table) != expected:
            raise DesignError(
                f"{path}: {len(table)} rows for the {expected} steps the run made: the file is "
                "damaged"
            )
    return table


def telemetry_means(folder) -> dict:
    """Mean Strehl ratio and mean residual WFE [nm] over a complete run's telemetry."""
    return means_of_telemetry(read_telemetry(folder))


def means_of_telemetry(table) -> dict:
    """Mean Strehl ratio and mean residual WFE [nm] of a telemetry table."""
    return {
        "mean_strehl": float(np.mean(table["strehl"])),
        "mean_wfe_nm": float(np.mean(table["wfe_nm"])),
    }


class Run:
    """A run folder and the loop that fills it."""

    def __init__(self, folder: str | os.PathLike):
        self.folder = Path(folder)

    @property
    def record(self) -> dict | None:
        """The folder's run record, None when it holds none; an unreadable one is refused."""
        path = self.folder / RUN_FILE
        if not path.exists():
            return None
        try:
            record = json.loads(path.read_text("utf-8"))
        except (OSError, UnicodeDecodeError, ValueError) as error:
            raise DesignError(f"{path}: not a readable psisim run record ({error})") from None
        if not isinstance(record, dict) or not isinstance(record.get("config"), dict):
            raise DesignError(f"{path}: not a psisim run record (no configuration)")
        return record

    def holds_complete(self, config: SimulationConfig) -> bool:
        """Whether the folder holds the complete run of ``config`` (one to keep, not redo)."""
        record = self.record
        return (
            record is not None
            and record.get("status") == "complete"
            and record.get("config_hash") == config.config_hash
        )

    def prepare(
        self,
        config: SimulationConfig,
        engine_name: str,
        command: list[str],
        resume: bool,
        definition: dict | None = None,
        request: dict | None = None,
    ) -> SimulationConfig:
        """Check the folder and return the configuration to run (the stored one on resume);
        ``definition`` is the system and scenario as used (`psisim.config.recorded_definition`;
        None: a built-in system, named in the configuration); ``request`` what was asked
        (`psisim.request.RunRequest.to_dict`), from which today's definitions resolve it."""
        record = self.record
        if resume:
            if record is None:
                raise DesignError(f"--resume: {self.folder} holds no run to resume ({RUN_FILE})")
            if record["status"] == "complete":
                raise DesignError(f"--resume: the run in {self.folder} is already complete")
            return config_from_dict(record["config"])
        if record is not None:
            raise DesignError(
                f"--out {self.folder}: already holds a run; use another folder or --resume"
            )
        writable_folder(self.folder, "--out")
        _write_json(
            self.folder / RUN_FILE,
            {
                "status": "interrupted",
                "engine": engine_name,
                "config": config.to_dict(),
                "config_hash": config.config_hash,
                "calibration_key": config.calibration_key,
                "seed": config.seed,
                "software": software_versions(),
                "machine": machine_description(),
                "command": command,
                "started": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
                "checkpoint_layout": CHECKPOINT_VERSION,
                "wall_time_s": 0.0,
            }
            | ({"definition": definition} if definition is not None else {})
            | ({"request": request} if request is not None else {}),
        )
        return config

    def execute(self, loop, config: SimulationConfig, progress=None) -> dict:
        """Run (or resume) ``loop``, the loop of ``config``, to the end and write the products."""
        record = self.record
        accumulator = Accumulator(loop.camera.shape, config.steps_per_second)
        checkpoint = self.folder / CHECKPOINT_FILE
        if checkpoint.exists():
            saved = read_checkpoint(checkpoint)
            loop.restore(saved["engine"])
            accumulator = saved["accumulator"]
        interval = max(1, round(config.checkpoint_interval * config.frame_rate))
        wall_start, wall_before = time.perf_counter(), record.get("wall_time_s", 0.0)
        if progress is not None:
            progress(loop.step_index)
        try:
            with loop.stepping(), held_interrupts() as interrupted:
                while loop.step_index < config.steps:
                    accumulator.add(loop.step())
                    if progress is not None:
                        progress(1)
                    if loop.step_index % interval == 0 and loop.step_index < config.steps:
                        self._checkpoint(loop, accumulator)
                    if interrupted():
                        raise KeyboardInterrupt
        except KeyboardInterrupt:
            self._checkpoint(loop, accumulator)
            record["wall_time_s"] = wall_before + time.perf_counter() - wall_start
            self.write_record(record)
            raise
        accumulator.close_plane()
        record["wall_time_s"] = wall_before + time.perf_counter() - wall_start
        return self.finish(loop, config, accumulator, record)

    def write_record(self, record: dict) -> None:
        _write_json(self.folder / RUN_FILE, record)

    def finish(self, loop, config: SimulationConfig, accumulator, record: dict) -> dict:
        """Write the products of the run's whole loop (``accumulator``), mark it complete."""
        self._write_products(loop, config, accumulator)
        record.setdefault("machine", machine_description())  # records made before it was kept
        record.update(
            loop=loop_health(accumulator.telemetry["wfe_nm"]),
            tip_tilt_residual_mas=tip_tilt_residual(accumulator.telemetry),
            status="complete",
            finished=datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            calibration_reused=loop.calibration.reused,
        )
        self.write_record(record)
        (self.folder / CHECKPOINT_FILE).unlink(missing_ok=True)
        write_report_section(self.folder)
        return record

    def _checkpoint(self, loop, accumulator) -> None:
        state = {"version": CHECKPOINT_VERSION, "engine": loop.state(), "accumulator": accumulator}
        write_atomically(
            self.folder / CHECKPOINT_FILE,
            lambda tmp: tmp.write_bytes(pickle.dumps(state, protocol=5)),
        )

    def _write_products(self, loop, config: SimulationConfig, accumulator) -> None:
        camera = loop.camera
        table = Table(
            {column: np.array(values) for column, values in accumulator.telemetry.items()}
        )
        table["time_s"].unit = "s"
        for column in table.colnames:
            if column.endswith("_nm"):
                table[column].unit = "nm"
        table.meta.update(
            system=config.system,
            scenario=config.scenario,
            config_hash=config.config_hash,
            seed=config.seed,
            science_wavelength_um=config.science_wavelength * 1e6,
        )
        write_atomically(
            self.folder / "telemetry.ecsv",
            lambda tmp: table.write(tmp, format="ascii.ecsv", overwrite=True),
        )
        _write_cube(
            self.folder / "psf.fits",
            accumulator.psf_planes,
            accumulator.plane_steps,
            camera.unaberrated_psf,
            config,
            camera,
            "PSF",
        )
        _write_cube(
            self.folder / "coronagraph.fits",
            accumulator.coronagraph_planes,
            accumulator.plane_steps,
            camera.unaberrated_lyot_psf,
            config,
            camera,
            "coronagraphic image",
        )
        if loop.modal_gains is not None:
            write_atomically(
                self.folder / "modal_gains.ecsv",
                lambda tmp: loop.modal_gains.write(tmp, format="ascii.ecsv", overwrite=True),
            )
        if accumulator.maps is not None and loop.subspaces is not None:
            _write_maps(self.folder / "residual_maps.fits", accumulator.maps, loop, config)
        _write_snapshot(
            self.folder / "snapshot.fits",
            accumulator.last,
            config,
            camera,
            loop.pyramid.estimator.slope_maps,
        )


def command_line() -> list[str]:
    """The command line of this process, as a run records it."""
    return [Path(sys.argv[0]).name, *sys.argv[1:]]


@dataclass(frozen=True)
class RunPlan:
    """What a run folder gets: its complete run kept as it is (``kept``), or the loop of
    ``config`` run with ``engine`` (``resumed`` from its checkpoint or segments, or started),
    in ``segments`` (count, burn-in [s]) or not (None)."""

    run: Run
    config: SimulationConfig | None
    engine: str
    kept: bool = False
    resumed: bool = False
    segments: tuple[int, float] | None = None


def _segmenting(config, record: dict, segments, burn_in: float, resumed: bool):
    """(segments, burn-in [s]) of a segmented run, or None: as asked for a new run (checked
    before anything is written), as recorded on a resumed one (where a different count is
    refused)."""
    from psisim.studies.segments import segment_bounds

    recorded = record.get("segments")
    if recorded is not None:
        if segments not in (None, recorded["count"]):
            raise DesignError(
                f"--segments {segments}: this run was started as {recorded['count']} "
                "segments; resume it with those"
            )
        return recorded["count"], recorded["burn_in_s"]
    if segments is None:
        return None
    if resumed:
        raise DesignError("--segments: this run was started unsegmented; resume it without")
    if burn_in < 0:
        raise DesignError(f"--burn-in {burn_in:g}: must be zero or more seconds")
    segment_bounds(config, segments)  # refuses a count the run cannot be cut into
    return segments, burn_in


def plan_run(
    folder,
    config: SimulationConfig | None,
    engine: str = "fast",
    *,
    reuse: bool = False,
    resume: bool = False,
    segments: int | None = None,
    burn_in: float = 0.1,
    store=None,
    command: list[str] | None = None,
    definition: dict | None = None,
    request: dict | None = None,
) -> RunPlan:
    """Decide what ``folder`` gets, the one place that does (`RunPlan`), and write the record of
    a new run: ``reuse`` keeps a complete run of ``config`` and resumes an interrupted one,
    refusing another configuration's; ``resume`` goes on with the folder's run (``config`` not
    needed); otherwise a new run is started, its memory, segments and stored calibration
    (``store``) checked before anything is written."""
    from psisim.engines.assembly import engine_kind

    run, command = Run(folder), command or command_line()
    record = run.record
    if reuse and not resume and record is not None:
        if record.get("config_hash") != config.config_hash:
            raise DesignError(
                f"--reuse: {run.folder} holds a run of another configuration; remove it to start "
                "afresh"
            )
        if record["status"] == "complete":
            return RunPlan(run, None, record["engine"], kept=True)
        resume = True  # the same configuration, interrupted: go on with it
    if resume:
        layout = record.get("checkpoint_layout", 1) if record is not None else 1
        if layout > CHECKPOINT_VERSION:
            raise DesignError(
                f"--resume: {run.folder} was checkpointed in layout version {layout}, newer than "
                f"this psisim's ({CHECKPOINT_VERSION}); resume it with the psisim that wrote it"
            )
        config = run.prepare(None, engine, command, resume=True)  # refuses a missing record
        plan_segments = _segmenting(config, record, segments, burn_in, resumed=True)
        return RunPlan(run, config, record["engine"], resumed=True, segments=plan_segments)
    kind = engine_kind(engine)
    kind.check_memory(config)  # before anything is written or built
    plan_segments = _segmenting(config, {}, segments, burn_in, resumed=False)
    if store is not None:
        store.holds(kind.store_key(config))  # a damaged one refused now
    config = run.prepare(config, engine, command, False, definition, request)
    return RunPlan(run, config, engine, segments=plan_segments)


def carry_out(plan: RunPlan, store, progress=None, client=None, report=print, loop=None) -> dict:
    """Run what ``plan`` says (nothing for a kept run) and return the run's record: the loop
    (``loop``, or built and calibrated into ``store`` here) stepped here, or as segments on the
    Dask ``client``."""
    from psisim.engines.assembly import engine_kind

    if plan.kept:
        return plan.run.record
    if loop is None:
        loop = engine_kind(plan.engine).build(plan.config, store)
    if plan.segments is None:
        return plan.run.execute(loop, plan.config, progress=progress)
    from psisim.studies.segments import execute_segmented

    return execute_segmented(
        plan.run, loop, plan.config, store.root, client, *plan.segments, report=report
    )


def simulate(config: SimulationConfig, folder, store, engine_name: str = "fast", progress=None):
    """Make sure ``folder`` holds the complete run of ``config``: a complete run of the same
    configuration is reused, an interrupted one resumed, a missing one started. Returns the run
    record. A folder holding a run of another configuration is refused."""
    plan = plan_run(folder, config, engine_name, reuse=True)
    return carry_out(plan, store, progress)
