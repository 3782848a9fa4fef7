"""What the WFS detector's noise costs a frame: the estimator's reading of one detector frame
under photon noise only (the paper's, one Poisson draw a pixel) and with the detector
(``noise = "detector"``: Poisson, the avalanche's gamma draw, the read noise's normal draw).

    .venv/bin/python bench/wfs_detector.py [--system psi-red] [--repeats 20] [--rounds 5]

On the system's full configuration, a frame of uniform pupil images; ``raw_slopes`` with a
generator (``PyramidEstimator``), alternating the two ``--rounds`` times, each the median of
``--repeats`` calls. Prints JSON: milliseconds of each and the ratio of the medians; compare them
with the whole step's time in BENCHMARKS.md (PSI-Red 227 ms, Keck II 3.5 ms).
"""

from __future__ import annotations

import argparse
import json
import statistics
import timeit

import numpy as np

from psidesign.definitions.scenario import scenario_for
from psidesign.definitions.system import load_system
from psisim.config import simulation_config
from psisim.wavefront_sensing.pyramid import PyramidEstimator


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--system", default="psi-red")
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    system = load_system(args.system)
    estimators = {}
    for noise in ("photon", "detector"):
        config = simulation_config(system, scenario_for(system, None, [f'noise="{noise}"']), 0.01)
        estimators[noise] = PyramidEstimator.of(config)
        estimators[noise].reference_slopes = 0.0
    size = 2 * config.pupil_separation_px
    image = np.full(size * size, 1 / (np.pi * config.pupil_px**2))
    rng = np.random.default_rng(1)
    times = {noise: [] for noise in estimators}
    for _ in range(args.rounds):
        for noise, estimator in estimators.items():
            calls = timeit.repeat(lambda e=estimator: e.raw_slopes(image, rng), number=1,
                                  repeat=args.repeats)  # fmt: skip
            times[noise].append(1e3 * statistics.median(calls))
    medians = {noise: statistics.median(values) for noise, values in times.items()}
    print(
        json.dumps(
            {
                "system": args.system,
                "frame_ms": medians,
                "detector_over_photon": medians["detector"] / medians["photon"],
                "extra_ms": medians["detector"] - medians["photon"],
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
