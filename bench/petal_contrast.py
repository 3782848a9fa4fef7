"""What PSI-Red's petal modes left by the loop cost in raw contrast at 1-10 lambda/D (issue 29).

The petal modes (the pistons of the pupil's fragments between the spider arms, orthogonal to
piston, tip and tilt: `psisim.optics.pupil_modes.petal_modes`) are held by the loop to a few nm
RMS (`petal_nm` in a run's telemetry), and move slowly: they add to the long exposure as a
quasi-static speckle, not averaged away like the fast residual. Here each of ``--draws`` random
combinations of them at ``--rms`` [nm of wavefront] is put through the system's science camera
(vortex and Lyot stop, the science wavelength) alone, and the azimuthal mean of the raw contrast
(units of the unaberrated PSF's peak) is printed per lambda/D against the flat pupil's.

    .venv/bin/python bench/petal_contrast.py --system psi-red --rms 7.2
"""

from __future__ import annotations

import argparse

import numpy as np
from study_loop import study_config

from psisim.optics import pupils
from psisim.optics.pupil_modes import PupilModes, petal_modes
from psisim.optics.science_camera import ScienceCamera


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--system", default="psi-red")
    parser.add_argument("--rms", type=float, default=7.2, help="nm of wavefront RMS")
    parser.add_argument("--draws", type=int, default=20)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()
    config = study_config(args.system, args.set)
    grid = pupils.make_pupil_grid(config)
    aperture = pupils.telescope_aperture(config, grid)
    modes = PupilModes(grid, aperture)
    petals = petal_modes(pupils.pupil_fragments(config, grid, aperture), modes)
    camera = ScienceCamera.of(config, grid, aperture)
    focal = camera.focal_grid
    radius = np.hypot(focal.x, focal.y) / (config.science_wavelength / config.diameter)
    rings = np.arange(1, 11)

    def profile(image):
        return np.array([np.mean(image[(radius >= r - 0.5) & (radius < r + 0.5)]) for r in rings])

    flat = profile(camera.coronagraphic(np.zeros(grid.size)))
    rng = np.random.default_rng(29)
    aberrated = []
    for _ in range(args.draws):
        coefficients = rng.normal(size=len(petals))
        wavefront = coefficients @ petals
        wavefront *= args.rms * 1e-9 / modes.rms(wavefront)
        aberrated.append(profile(camera.coronagraphic(wavefront)))
    aberrated = np.array(aberrated)
    print(
        f"{config.system}: {len(petals)} petal modes at {args.rms} nm RMS, "
        f"{args.draws} draws, at {config.science_wavelength * 1e6:.2f} um"
    )
    print("lambda/D  flat      petals (median)  petals - flat (median, max)")
    for ring, base, values in zip(rings, flat, aberrated.T, strict=True):
        added = values - base
        print(
            f"{ring:8d}  {base:.2e}  {np.median(values):.2e}         "
            f"{np.median(added):.2e}, {np.max(added):.2e}"
        )


if __name__ == "__main__":
    main()
