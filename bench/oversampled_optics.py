"""The experiment behind the README's "Known problem": a scaled PSI-Red loop (40 actuators) whose
pyramid detector has the paper's 1.3 pixels per actuator (52 px pupils), with the optics (pupil,
DM, turbulence) sampled either at the detector's resolution, as the engines do now, or at twice it
with the pyramid's images binned 2x2 onto the detector.

    .venv/bin/python bench/oversampled_optics.py [--steps 5000] [--oversampling 1|2]

Prints the mean residual WFE of every 100 steps. Measured 2026-12-13 (5000 steps): oversampling 1
diverges within 0.4 s; oversampling 2 holds 121-148 nm for the whole 5 s. An experiment, not an
engine: the binning is grafted onto `FastEngine` here (its `frames` and a second, detector-sized
`PyramidWFS` for the slopes), to decide how the engines should sample PSI-Red.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile

import numpy as np

from psidesign.definitions import split_overrides
from psidesign.scenario import scenario_for
from psidesign.system import load_system
from psisim.calibration import CalibrationStore
from psisim.config import simulation_config
from psisim.fast import FastEngine
from psisim.pyramid import PyramidWFS, make_output_grid

ACTUATORS, DETECTOR_PX = 40, 52  # 1.3 px per actuator, as the paper's 156 px for 120


def binned_engine(oversampling: int):
    """A FastEngine class whose pyramid frames are binned ``oversampling`` x ``oversampling``."""

    class Binned(FastEngine):
        def _build_optics(self) -> None:
            super()._build_optics()
            self._optics_wfs = self.wfs
            detector = dataclasses.replace(
                self.config, pupil_px=DETECTOR_PX, pupil_separation_px=round(1.5 * DETECTOR_PX)
            )
            self.wfs = PyramidWFS.__new__(PyramidWFS)  # only its slope extraction is used
            self.wfs.config = detector
            self.wfs.output_grid = make_output_grid(detector)
            self.wfs._indices = self.wfs._subaperture_indices()
            self.wfs.reference_slopes = None

        def frames(self, opd):
            fields = self._fields(opd, self.config.wfs_wavelength)
            images = self.backend.to_numpy(self._optics_wfs.image_of_fields(fields))
            n, b = self._optics_wfs.output_grid.shape[0], oversampling
            images = images.reshape(len(images), n // b, b, n // b, b).sum(axis=(2, 4))
            return images.reshape(len(images), -1)

    return Binned


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--oversampling", type=int, choices=(1, 2), default=2)
    args = parser.parse_args()
    fine = args.oversampling * DETECTOR_PX
    overrides = [
        f"dm.actuators_across={ACTUATORS}",
        f"wfs.pupil_px={fine}",
        f"wfs.pupil_separation_px={round(1.5 * fine)}",
        "wfs.modulation_steps=12",
    ]
    system_overrides, scenario_overrides = split_overrides(overrides)
    system = load_system("psi-red", system_overrides)
    config = simulation_config(system, scenario_for(system, None, scenario_overrides), 1.0, 1)
    with tempfile.TemporaryDirectory() as store:
        engine = binned_engine(args.oversampling)(config, CalibrationStore(store))
        wfe = np.array([engine.step()["wfe_nm"] for _ in range(args.steps)])
    means = [f"{np.mean(wfe[k : k + 100]):.0f}" for k in range(0, args.steps, 100)]
    print(f"oversampling {args.oversampling}: WFE per 100 steps [nm]: {' '.join(means)}")


if __name__ == "__main__":
    main()
