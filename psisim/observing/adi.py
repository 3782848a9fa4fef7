"""Angular differential imaging of an observation's cube, with the field's own library, VIP-HCI.

The frames are processed by VIP (Gomez Gonzalez et al. 2017, AJ 154, 7; Christiaens et al. 2023,
JOSS 8, 4774): median ADI (`vip_hci.psfsub.median_sub`) and full-frame PCA-ADI
(`vip_hci.psfsub.pca`) on the parallactic angles. The 5-sigma contrast curves are VIP's
`vip_hci.metrics.contrast_curve`: the noise in annuli of one FWHM, the algorithm's throughput
measured by injecting fake companions (with the vortex's off-axis transmission), and the
small-sample correction of Mawet et al. 2014 (student-t). The raw curve of the same frames is the
same measurement on their median without subtraction or derotation (what one long exposure of the
sequence holds), so the two differ only by the processing. A companion's signal-to-noise is VIP's
`vip_hci.metrics.snr` at its position in the derotated image (Mawet et al. 2014's two-sample t).
"""

from __future__ import annotations

import math

import numpy as np

from psisim.observing.frames import Cube
from psisim.observing.observation import Companion

#: The separations [lambda/D] a summary quotes (``psisim observe --format json``).
SUMMARY_SEPARATIONS = (2, 3, 5, 10)


def _quiet():
    """VIP prints progress and warns of its own defaults; neither is the user's business."""
    import contextlib
    import io
    import warnings

    stack = contextlib.ExitStack()
    stack.enter_context(contextlib.redirect_stdout(io.StringIO()))
    stack.enter_context(warnings.catch_warnings())
    warnings.simplefilter("ignore")
    return stack


def raw_median(cube, angle_list, verbose=False, **_):  # VIP reads these argument names
    """The frames' median, neither subtracted nor derotated."""
    return np.median(cube, axis=0)


def median_adi(cube, angle_list, verbose=False, **_):
    """Median ADI: each frame less the frames' median, derotated, median-combined."""
    import vip_hci

    return vip_hci.psfsub.median_sub(cube=cube, angle_list=angle_list, verbose=False)


def pca_adi(cube, angle_list, ncomp=5, verbose=False, **_):
    """Full-frame PCA-ADI with ``ncomp`` components."""
    import vip_hci

    return vip_hci.psfsub.pca(cube=cube, angle_list=angle_list, ncomp=ncomp, verbose=False)


def methods(components) -> dict:
    """The processings compared: name -> (function, its options)."""
    chosen = {"raw": (raw_median, {}), "median-adi": (median_adi, {})}
    return chosen | {f"pca-{n}": (pca_adi, {"ncomp": n}) for n in components}


def contrast_5_sigma(cube: Cube, algorithm, options: dict):
    """VIP's student-t corrected 5-sigma contrast of the companion-free frames processed by
    ``algorithm``: (separations [px], contrast, throughput). The raw median's fake companions
    are injected without the sky's rotation (one long exposure does not turn)."""
    import vip_hci

    angles = np.zeros_like(cube.angles_deg) if algorithm is raw_median else cube.angles_deg
    with _quiet():
        table = vip_hci.metrics.contrast_curve(
            cube.frames,
            angles,
            cube.template,
            cube.fwhm_px,
            cube.pixel_arcsec,
            cube.star_flux,
            algorithm,
            sigma=5,
            nbranch=1,
            student=True,
            transmission=cube.transmission,
            plot=False,
            verbose=False,
            **options,
        )
    distance = table["distance"].to_numpy()
    return distance, table["sensitivity_student"].to_numpy(), table["throughput"].to_numpy()


def companion_position(cube: Cube, companion: Companion) -> tuple[float, float]:
    """Its (x, y) [px] in a derotated (north up, east left) image."""
    centre = cube.noiseless.shape[-1] // 2  # VIP's centre of an even frame
    radius = companion.separation_lambda_d / cube.pixel_lambda_d
    theta = math.radians(companion.position_angle_deg + 90)
    return centre + radius * math.cos(theta), centre + radius * math.sin(theta)


def companion_snr(image: np.ndarray, cube: Cube, companion: Companion) -> float:
    """VIP's signal-to-noise of ``companion`` in a derotated ``image``."""
    import vip_hci

    with _quiet():
        return float(vip_hci.metrics.snr(image, companion_position(cube, companion), cube.fwhm_px))
