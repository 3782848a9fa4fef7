"""The frames of an observation: one run per frame, as Dask tasks, then the cube of their images.

Each frame is a complete run (`psisim.products.run.simulate`) in ``<out>/frames/frame-NNN``: a
frame already complete is kept (a sequence resumes frame by frame), one that fails is reported
and leaves the others to finish. The cube's frames are the runs' summed coronagraphic images (in
the unaberrated PSF's peak per loop frame, as the runs write them), read as the science detector
reads them when the scenario has ``noise = "detector"``, after the companions are added: each is
the Lyot-stopped off-axis PSF, scaled to its contrast and turned with the sky (VIP's
`cube_inject_companions`, on the parallactic angles), times the vortex's off-axis transmission at
its separation (`vortex_transmission`); `Cube.observed` adds any companions to the frames read.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from psisim.observing.observation import Observation

#: Where a frame's run is kept under the observation's folder.
FRAMES = "frames"


def frame_folder(out: Path, index: int) -> Path:
    return Path(out) / FRAMES / f"frame-{index:03d}"


def frame_task(config, folder: str, store_root: str, calibrated: str) -> str:
    """Run (or reuse, or resume) one frame; ``calibrated`` (the calibration task's result)
    makes Dask start it only once the calibration is in the store."""
    from psisim.control.calibration import CalibrationStore
    from psisim.products.run import simulate

    simulate(config, folder, CalibrationStore(store_root), "fast")
    return folder


def simulate_frames(observation: Observation, out, client, store_root, report=print) -> dict:
    """Every frame's run on ``client``; returns {index: None, or the error of a failed frame}."""
    from distributed import as_completed

    from psisim.products.run import Run
    from psisim.studies.sweep import calibrate_task, error_line

    out, store_root = Path(out).resolve(), Path(store_root).resolve()
    status, pending = {}, []
    for index in range(observation.frames):
        config = observation.frame_config(index)
        if Run(frame_folder(out, index)).holds_complete(config):
            status[index] = None
        else:
            pending.append(index)
    kept = len(status)
    calibrated = None
    if pending:
        config = observation.frame_config(pending[0])  # the frames share one calibration
        calibrated = client.submit(calibrate_task, config, str(store_root), pure=False)
    futures = {
        client.submit(
            frame_task,
            observation.frame_config(index),
            str(frame_folder(out, index)),
            str(store_root),
            calibrated,
            key=f"{observation.name}-frame-{index:03d}",
            pure=False,
        ): index
        for index in pending
    }
    report(_progress(kept, 0, observation.frames))
    failed = 0
    for future in as_completed(futures):
        index = futures[future]
        try:
            future.result()
            status[index] = None
        except Exception as error:  # a frame's failure loses that frame only
            status[index] = error_line(error)
            failed += 1
            report(f"frame {index} failed: {status[index]}")
        report(_progress(sum(v is None for v in status.values()), failed, observation.frames))
    return dict(sorted(status.items()))


def _progress(done: int, failed: int, total: int) -> str:
    return f"frames: {done}/{total} done, {failed} failed"


def vortex_transmission(config, separations_lambda_d, lyot_light: float) -> np.ndarray:
    """The vortex's off-axis transmission at each separation [lambda/D]: an unaberrated point
    source's light in the whole image through the vortex and the Lyot stop, over
    ``lyot_light``, its light through the Lyot stop alone (the runs' ``off_axis_psf`` summed):
    0 on axis for a perfect vortex, towards 1 far from it."""
    from psisim.engines import fast

    parts = fast.parts(config)
    camera, x = parts.camera, np.asarray(parts.grid.x)
    return np.array(
        [
            np.sum(camera.coronagraphic(s * camera.optics.wavelength * x / config.diameter))
            / lyot_light
            for s in separations_lambda_d
        ]
    )


@dataclass(frozen=True)
class Cube:
    """An observation's frames as the runs made them: (N, ny, nx) noiseless coronagraphic
    images, their parallactic angles [deg], the star's off-axis image (the companions'
    template, per frame's exposure), its flux in an aperture one FWHM across, the pixel scale,
    the vortex's transmission, and how the science detector reads each frame (None: noiseless).
    """

    noiseless: np.ndarray
    angles_deg: np.ndarray
    indices: np.ndarray
    template: np.ndarray
    star_flux: float
    fwhm_px: float
    pixel_arcsec: float
    pixel_lambda_d: float
    transmission: np.ndarray  # (2, n): separations [px] and the vortex's transmission
    noises: tuple
    exposure_s: float

    @property
    def frames(self) -> np.ndarray:
        """The frames without companions, as read."""
        return self.observed(())

    def observed(self, companions) -> np.ndarray:
        """The frames with ``companions`` on the sky (VIP's injection, on the parallactic
        angles, times the vortex's transmission at each separation), then read by the detector
        (the same draws of its noise whatever the companions)."""
        import vip_hci

        cube = self.noiseless
        for companion in companions:
            cube = vip_hci.fm.cube_inject_companions(
                cube,
                self.template / self.star_flux,
                self.angles_deg,
                flevel=companion.contrast * self.star_flux,
                rad_dists=[companion.separation_lambda_d / self.pixel_lambda_d],
                theta=companion.position_angle_deg + 90,  # VIP's from +x, ours from north (+y)
                transmission=self.transmission,
                verbose=False,
            )
        return np.array(
            [
                frame if noise is None else noise.read(frame[None], self.exposure_s)[0]
                for noise, frame in zip(self.noises, cube, strict=True)
            ]
        )


def assemble_cube(observation: Observation, out, status: dict) -> Cube:
    """The cube of the frames that ran (a failed frame is left out, with its angle)."""
    from psisim.products.contrast import aperture_flux, star_position
    from psisim.products.exposures import read_run_images

    indices = np.array([index for index, error in status.items() if error is None])
    images = [read_run_images(frame_folder(out, index)) for index in indices]
    first = images[0]
    loop_frames = float(np.sum(first.plane_frames))
    fwhm = 1 / first.pixel_lambda_d
    template = first.off_axis_psf * loop_frames
    star_flux = loop_frames * aperture_flux(
        first.off_axis_psf, star_position(template.shape), fwhm / 2
    )
    noiseless = np.array([run.coronagraph.sum(axis=0) for run in images])
    separations = np.arange(0.0, noiseless.shape[-1] / 2 * first.pixel_lambda_d, 0.25)
    light = float(np.sum(first.off_axis_psf))
    transmission = np.array(
        [separations / first.pixel_lambda_d, vortex_transmission(first.config, separations, light)]
    )
    return Cube(
        noiseless,
        observation.epochs.parallactic_angle.to_value("deg")[indices],
        indices,
        _centred_template(template, fwhm),
        star_flux,
        fwhm,
        first.pixel_arcsec,
        first.pixel_lambda_d,
        transmission,
        tuple(run.noise for run in images),
        loop_frames * first.frame_s,
    )


def _centred_template(template: np.ndarray, fwhm: float) -> np.ndarray:
    """The template cut to an odd square of about 8 FWHM around its centre (VIP's size)."""
    half = max(3, math.ceil(4 * fwhm))
    centre = template.shape[0] // 2
    return template[centre - half : centre + half + 1, centre - half : centre + half + 1]
