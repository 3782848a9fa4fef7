"""Exposures of a run: its per-second planes summed into N exposures of T seconds.

The paper (section 3.2) sums the simulated seconds into thirty-three 18-s exposures to match the
NIRC2 frames; a run's scenario names its exposure (``exposure``), ``--exposure`` overrides it, and
without either, or when the run is shorter than the scenario's exposure, the whole run is one
exposure. An exposure must be a whole number of the run's
planes; planes left over after the last whole exposure are not used (the header says how many).
The exposures are written next to the run as FITS cubes: ``exposures/coronagraph_<T>s.fits`` and
``exposures/psf_<T>s.fits``. Under the paper's photon noise they are the noiseless sums; with the
run's scenario's ``noise = "detector"`` (or ``psisim contrast --noise detector``), as the science
detector reads them, background, photon and read noise in (`psisim.optics.science_detector`;
the header's NOISE, STARPEAK, BKG, DARK, RDNOISE and NREADS say how).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from astropy.io import fits
from astropy.table import Table

from psidesign.errors import DesignError
from psidesign.files import write_atomically
from psisim.config import SimulationConfig, run_definition
from psisim.optics.science_detector import ScienceNoise, science_noise
from psisim.products.contrast import MedianContrast, median_contrast
from psisim.products.run import read_product, recorded_run


@dataclass(frozen=True)
class RunImages:
    """The science images of a complete run, as written by `psisim.products.run.Run`.

    Attributes
    ----------
    folder : Path
    config : SimulationConfig
    record : the run's run.json
    coronagraph, psf : (P, ny, nx) per-plane sums, in units of the unaberrated PSF peak per frame
    plane_frames : (P,) frames in each plane
    off_axis_psf : (ny, nx) the unaberrated PSF through the Lyot stop, one frame
    unaberrated_psf : (ny, nx) the unaberrated PSF without the Lyot stop, one frame
    headers : the primary headers of coronagraph.fits and psf.fits
    noise : how the science detector reads its exposures (None: noiseless, photon noise only in
        the WFS, as the paper; `psisim.optics.science_detector`)
    """

    folder: Path
    config: SimulationConfig
    record: dict
    coronagraph: np.ndarray
    psf: np.ndarray
    plane_frames: np.ndarray
    off_axis_psf: np.ndarray
    unaberrated_psf: np.ndarray
    headers: dict
    noise: ScienceNoise | None = None

    @property
    def pixel_lambda_d(self) -> float:
        return float(self.headers["coronagraph"]["PIXLAMD"])

    @property
    def pixel_arcsec(self) -> float:
        return float(self.headers["coronagraph"]["PIXMAS"]) / 1000  # as the run wrote it

    @property
    def loop_diverged(self) -> bool:
        """Whether the run recorded a diverging loop (`psisim.products.run.loop_health`)."""
        return bool(self.record.get("loop", {}).get("diverged", False))

    @property
    def frame_s(self) -> float:
        return 1 / self.config.frame_rate


def _read_cube(path: Path):
    """A run's per-second cube: planes, header, unaberrated image and frames per plane."""
    with fits.open(path) as hdus:
        return (
            np.asarray(hdus[0].data, dtype=float),
            hdus[0].header.copy(),
            np.asarray(hdus["UNABERRATED"].data, dtype=float),
            np.asarray(Table.read(hdus["PLANES"])["frames"], dtype=int),
        )


def read_run_images(folder, noise: str | None = None) -> RunImages:
    """Read a complete run folder; a folder that is not one is refused in one line.

    ``noise`` (``photon`` or ``detector``) replaces the run's scenario's noise model for the
    exposures (None: the scenario's own; a run recorded without its definition predates the
    detectors: photon noise only)."""
    folder = Path(folder)
    record, config = recorded_run(folder)
    if record.get("status") != "complete":
        raise DesignError(
            f"{folder}: the run is {record.get('status', 'of unknown status')}, so it has no "
            f"frames yet; finish it with psisim run --resume --out {folder}"
        )
    for name in ("telemetry.ecsv", "snapshot.fits"):  # read later; the cubes are read here
        if not (folder / name).is_file():
            raise DesignError(f"{folder}: the run is incomplete ({name} is missing)")
    cubes, headers, unaberrated = {}, {}, {}
    for kind in ("coronagraph", "psf"):
        cubes[kind], headers[kind], unaberrated[kind], planes = read_product(
            folder / f"{kind}.fits", "run image cube", _read_cube
        )
        if kind == "coronagraph":
            plane_frames = planes
    return RunImages(
        folder,
        config,
        record,
        cubes["coronagraph"],
        cubes["psf"],
        plane_frames,
        unaberrated["coronagraph"],
        unaberrated["psf"],
        headers,
        _recorded_noise(record, config, noise),
    )


def _recorded_noise(record: dict, config: SimulationConfig, noise: str | None):
    """The science detector of the definition a run ran (`science_noise`), ``noise`` replacing
    its scenario's noise model when given."""
    if noise is None and "definition" not in record:
        return None  # recorded before the detectors existed: the paper's photon noise
    system, scenario, _ = run_definition(record, config)
    if noise is not None:
        scenario = dataclasses.replace(scenario, noise=noise)
    return science_noise(system, scenario, config)


@dataclass(frozen=True)
class Exposures:
    """Exposures of T seconds: (N, ny, nx) sums, the frames in each, and the planes unused."""

    coronagraph: np.ndarray
    psf: np.ndarray
    frames: np.ndarray
    exposure_s: float
    unused_planes: int


def sum_exposures(images: RunImages, exposure_s: float | None = None) -> Exposures:
    """Sum consecutive planes into exposures of ``exposure_s`` (default: the scenario's, else
    the whole run)."""
    frames = images.plane_frames
    run_s = float(np.sum(frames)) * images.frame_s
    if exposure_s is None:  # the scenario's, when the run holds one; else the whole run
        scenario_s = images.config.exposure
        exposure_s = scenario_s if scenario_s and scenario_s <= run_s * (1 + 1e-9) else run_s
    if not (math.isfinite(exposure_s) and exposure_s > 0):
        raise DesignError(f"--exposure {exposure_s:g}: expected a positive number of seconds")
    if exposure_s > run_s * (1 + 1e-9):
        raise DesignError(
            f"--exposure {exposure_s:g} s is longer than the run in {images.folder} ({run_s:g} s)"
        )
    plane_s = frames[0] * images.frame_s
    per_exposure = exposure_s / plane_s
    if abs(per_exposure - round(per_exposure)) > 1e-6 * per_exposure:
        raise DesignError(
            f"--exposure {exposure_s:g} s: must be a whole number of the run's {plane_s:g} s planes"
        )
    per_exposure = round(per_exposure)
    count = len(frames) // per_exposure

    def grouped(cube):
        used = cube[: count * per_exposure]
        return used.reshape(count, per_exposure, *cube.shape[1:]).sum(axis=1)

    def read(cube, stream):  # as the science detector reads the exposures
        summed = grouped(cube)
        return summed if images.noise is None else images.noise.read(summed, exposure_s, stream)

    return Exposures(
        read(images.coronagraph, 0),
        read(images.psf, 1),
        grouped(frames),
        exposure_s,
        len(frames) - count * per_exposure,
    )


#: Random halves of a run's planes drawn for the spread of a run that makes one exposure.
HALF_DRAWS = 40


def half_exposures(images: RunImages, draws: int = HALF_DRAWS) -> Exposures:
    """``draws`` exposures, each the sum of a random half of the run's planes (seeded: the same
    every time), read as the science detector reads an exposure of half the run: the spread of
    a run of one exposure (`psisim.products.results.compare_runs`)."""
    planes = len(images.plane_frames)
    if planes < 2:
        raise DesignError(f"{images.folder}: one plane cannot be split into halves")
    rng = np.random.default_rng(0)
    chosen = np.array([rng.permutation(planes)[: planes // 2] for _ in range(draws)])
    frames = images.plane_frames[chosen].sum(axis=1)
    exposure_s = float(frames[0]) * images.frame_s

    def read(cube, stream):
        summed = cube[chosen].sum(axis=1)
        return summed if images.noise is None else images.noise.read(summed, exposure_s, stream)

    return Exposures(read(images.coronagraph, 2), read(images.psf, 3), frames, exposure_s, 0)


def write_exposures(images: RunImages, exposures: Exposures) -> list[Path]:
    """Write the exposure cubes under ``<run>/exposures/``; returns their paths."""
    folder = images.folder / "exposures"
    folder.mkdir(exist_ok=True)
    label = f"{exposures.exposure_s:g}s"
    paths = []
    cubes = (
        ("coronagraph", exposures.coronagraph, images.off_axis_psf),
        ("psf", exposures.psf, images.unaberrated_psf),
    )
    for kind, cube, reference in cubes:
        header = images.headers[kind].copy()
        header["EXPTIME"] = (exposures.exposure_s, "exposure of each plane [s]")
        header["NEXP"] = (len(cube), "number of exposures")
        header["UNUSED"] = (exposures.unused_planes, "run planes after the last whole exposure")
        header["BUNIT"] = ("peak of the unaberrated PSF per frame", "plane = sum of its frames")
        _noise_cards(header, images.noise, exposures.exposure_s)
        table = Table({"exposure": np.arange(len(cube)), "frames": exposures.frames})
        hdus = fits.HDUList(
            [
                fits.PrimaryHDU(cube, header),
                fits.ImageHDU(reference, name="UNABERRATED"),
                fits.BinTableHDU(table, name="EXPOSURES"),
            ]
        )
        path = folder / f"{kind}_{label}.fits"
        write_atomically(
            path, lambda tmp, h=hdus: h.writeto(tmp, output_verify="exception", overwrite=True)
        )
        paths.append(path)
    return paths


def _noise_cards(header, noise: ScienceNoise | None, exposure_s: float) -> None:
    """Say in a cube's header how its detector read it."""
    header["NOISE"] = ("detector" if noise else "none", "science detector noise in the planes")
    if noise is None:
        return
    header["STARPEAK"] = (noise.star_peak_electrons, "e- per frame in the unit (PSF peak)")
    header["BKG"] = (noise.background, "sky + warm optics [e-/s/pixel], subtracted")
    header["DARK"] = (noise.dark_current, "dark current [e-/s/pixel], subtracted")
    header["RDNOISE"] = (noise.read_noise, "read noise [e- per read]")
    header["NREADS"] = (noise.reads(exposure_s), "reads per exposure")


def contrast_of_run(folder, exposure_s: float | None = None, noise: str | None = None):
    """The exposures of a run (written as cubes) and their median contrast curve:
    (MedianContrast, Exposures, RunImages); ``noise`` as `read_run_images`."""
    return contrast_of_images(read_run_images(folder, noise), exposure_s)


def contrast_of_images(images: RunImages, exposure_s: float | None = None):
    """`contrast_of_run` of a run already read."""
    exposures = sum_exposures(images, exposure_s)
    write_exposures(images, exposures)
    return exposure_contrast(images, exposures), exposures, images


def exposure_contrast(images: RunImages, exposures: Exposures) -> MedianContrast:
    """The median contrast curve of a run's exposures (nothing written)."""
    return median_contrast(
        exposures.coronagraph,
        images.off_axis_psf,
        exposures.frames,
        images.pixel_lambda_d,
        images.pixel_arcsec,
        exposures.exposure_s,
    )
