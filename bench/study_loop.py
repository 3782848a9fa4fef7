"""A system's configuration and fast loop for the benches that study it, and their telemetry tables.

`study_config` is the configuration of a built-in system with ``--set`` options; `build` makes its
loop (its stored calibration) for a number of steps; `run` steps it, calling a hook after each
frame (a leak, a held mode), and keeps the telemetry columns `COLUMNS`; `print_means` prints them
meaned per block of frames.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from psidesign.definitions.documents import split_overrides
from psidesign.definitions.scenario import scenario_for
from psidesign.definitions.system import load_system
from psisim.config import simulation_config
from psisim.control.calibration import CalibrationStore, default_store_path
from psisim.engines import fast
from psisim.engines.assembly import assemble

#: The residual, the petal modes, the spider region, the outer ring and the low orders [nm].
COLUMNS = ("wfe_nm", "petal_nm", "spider_nm", "edge_nm", "low_order_nm")


def study_config(system_name: str, options: list[str], seed: int | None = None):
    """The 1 s configuration of ``system_name`` with ``options`` (KEY=VALUE: system and
    scenario overrides), at ``seed`` (None: the scenario's)."""
    system_overrides, scenario_overrides = split_overrides(options)
    system = load_system(system_name, system_overrides)
    config = simulation_config(system, scenario_for(system, None, scenario_overrides), 1.0)
    return config if seed is None else dataclasses.replace(config, seed=seed)


def build(system_name: str, options: list[str], steps: int, seed: int | None = None):
    """(config, parts, loop) of ``system_name`` with ``options`` (KEY=VALUE), ``steps`` long,
    at ``seed`` (None: the scenario's); its memory checked first, as `fast.build` does."""
    config = study_config(system_name, options, seed)
    config = dataclasses.replace(config, duration=(steps + 1) / config.frame_rate)
    fast.KIND.check_memory(config)
    parts = fast.parts(config)
    return config, parts, assemble(config, parts, CalibrationStore(default_store_path()))


def run(
    loop, steps: int, after: Callable[[int, dict], None] = lambda index, frame: None
) -> np.ndarray:
    """``steps`` frames of ``loop``, ``after(index, frame)`` called after each (the frame
    `psisim.engines.loop.Loop.step` returned); (steps, COLUMNS)."""
    rows = []
    with loop.stepping():
        for index in range(steps):
            frame = loop.step()
            after(index, frame)
            rows.append([frame[column] for column in COLUMNS])
    return np.array(rows)


def print_means(rows: np.ndarray, block: int = 50) -> None:
    """The columns of ``rows`` meaned per ``block`` frames."""
    print(f"{'frames':>9} " + " ".join(f"{column:>12}" for column in COLUMNS))
    for start in range(0, len(rows), block):
        means = rows[start : start + block].mean(axis=0)
        print(f"{start:>4}-{start + block - 1:<4} " + " ".join(f"{v:12.0f}" for v in means))


def spider_actuators(config, parts) -> np.ndarray:
    """The indices of the DM's actuators whose influence peaks within one actuator pitch of a
    spider arm (`psisim.optics.pupils.spider_shadows`)."""
    from psisim.optics import pupils

    pitch = config.diameter / config.actuators_across
    near = pupils.spider_shadows(config, parts.grid, parts.aperture, pitch)
    return np.flatnonzero(near[_influence_peaks(parts)])


def _influence_peaks(parts) -> np.ndarray:
    """The pupil-grid pixel where each actuator's influence function peaks."""
    return np.asarray(parts.mirror.matrix.tocsc().argmax(axis=0)).ravel()


def edge_actuators(config, parts, least_lit: float = 0.05) -> np.ndarray:
    """The indices of the DM's actuators whose influence peaks within one actuator pitch of the
    aperture's outer edge, or beyond it (`psisim.optics.pupils.depth_inside_edge`), with at
    least ``least_lit`` of their influence's power inside the aperture."""
    from psisim.engines.assembly import illuminated_fraction
    from psisim.optics import pupils

    pitch = config.diameter / config.actuators_across
    depth = pupils.depth_inside_edge(parts.grid, parts.aperture)
    peaks = _influence_peaks(parts)
    lit = illuminated_fraction(parts.mirror.influence, parts.aperture) >= least_lit
    return np.flatnonzero((depth[peaks] < pitch) & lit)
