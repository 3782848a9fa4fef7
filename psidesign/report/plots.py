"""Figures of the first-order design (matplotlib, drawn off-screen)."""

from __future__ import annotations

from pathlib import Path

from psidesign.errors import DesignError
from psidesign.files import write_atomically
from psidesign.first_order.wfs import PupilLayout


def pyplot():
    """matplotlib.pyplot on the off-screen Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


#: The formats a figure is written in, named by the file's extension (matplotlib's own).
FIGURE_FORMATS = ("png", "pdf", "svg")


def figure_format(path: str | Path, option: str = "figure") -> str:
    """The format a figure file's extension names, refused in one line (`DesignError`) when it
    is none of `FIGURE_FORMATS`: to be checked before the work whose figure it is."""
    kind = Path(path).suffix.lower().lstrip(".")
    if kind not in FIGURE_FORMATS:
        raise DesignError(
            f"{option} {path}: a figure is written as {', '.join('.' + f for f in FIGURE_FORMATS)}"
            " (the extension names the format)"
        )
    return kind


def save_figure(figure, path: str | Path) -> Path:
    """Save a figure atomically in the format its extension names (PNG at 110 dpi) and close
    it."""
    try:
        kind = figure_format(path)
        return write_atomically(path, lambda tmp: figure.savefig(tmp, format=kind, dpi=110))
    finally:
        pyplot().close(figure)


def plot_detector_layouts(layouts: dict[int, PupilLayout], title: str, path: str | Path) -> Path:
    """Draw the pupil images of each pyramid layout on the detector and save the figure
    atomically (`save_figure`)."""
    plt = pyplot()
    from matplotlib.patches import Circle, Rectangle

    figure, axes = plt.subplots(
        1, len(layouts), figsize=(5 * len(layouts), 5.4), squeeze=False, layout="constrained"
    )
    for axis, (faces, layout) in zip(axes[0], sorted(layouts.items(), reverse=True), strict=True):
        size = layout.detector_px
        axis.add_patch(Rectangle((0, 0), size, size, fill=False, lw=1.5, color="black"))
        colour = "tab:blue" if layout.fits else "tab:red"
        for x, y in layout.centres_px:
            axis.add_patch(Circle((x, y), layout.pupil_px / 2, alpha=0.35, color=colour))
            axis.plot(x, y, "+", color=colour)
        axis.set_xlim(-0.05 * size, 1.05 * size)
        axis.set_ylim(-0.05 * size, 1.05 * size)
        axis.set_aspect("equal")
        axis.set_xlabel("x [px]")
        axis.set_ylabel("y [px]")
        axis.set_title(
            f"{faces}-sided pyramid: {layout.pupil_px:g} px pupils, "
            f"{layout.separation_px:g} px apart\n"
            f"margin {layout.min_margin_px:.1f} px, gap {layout.min_gap_px:.1f} px"
            f"{'' if layout.fits else ' (does not fit)'}",
            fontsize=9,
        )
    figure.suptitle(title)
    return save_figure(figure, path)


def plot_warm_optics(analyses, path: str | Path) -> Path:
    """Bar charts of each system's warm-surface emissivities (stacked in beam order) and of its
    throughput, from `psidesign.thermal.warm_optics.analyse_warm_optics`."""
    plt = pyplot()
    figure, (left, right) = plt.subplots(1, 2, figsize=(10, 4), layout="constrained")
    names = [a.system.name for a in analyses]
    for index, analysis in enumerate(analyses):
        bottom = 0.0
        for surface, emissivity in zip(
            analysis.system.surfaces, analysis.emissivities, strict=True
        ):
            left.bar(
                index,
                emissivity,
                bottom=bottom,
                color="tab:red" if surface.group == "relay" else "tab:gray",
                edgecolor="white",
            )
            bottom += emissivity
        left.text(index, bottom, f"{analysis.emissivity_sum:.2f}", ha="center", va="bottom")
    left.set_xticks(range(len(names)), names)
    wavelength = analyses[0].reference_wavelength
    left.set_ylabel(f"emissivity at {wavelength.value:g} {wavelength.unit} (first-order sum)")
    left.set_title("warm surfaces: telescope (grey), relay (red)", fontsize=9)
    right.bar(names, [a.throughput for a in analyses], color="tab:blue")
    for index, analysis in enumerate(analyses):
        right.text(
            index, analysis.throughput, f"{analysis.throughput:.3f}", ha="center", va="bottom"
        )
    right.set_ylim(0, 1.05)
    right.set_ylabel("throughput of the warm surfaces")
    return save_figure(figure, path)


def plot_error_budget(budget, path: str | Path) -> Path:
    """The error terms (nm) and the analytic raw contrast of a `psidesign.budget.error_budget.
    ErrorBudget`."""
    plt = pyplot()
    figure, (left, right) = plt.subplots(1, 2, figsize=(11, 4), layout="constrained")
    names = [term.name for term in budget.terms]
    left.barh(names, [term.wfe_nm for term in budget.terms], color="tab:orange")
    left.axvline(
        budget.total_wfe_nm, color="black", ls="--", label=f"total {budget.total_wfe_nm:.0f} nm"
    )
    left.invert_yaxis()
    left.set_xlabel("wavefront error [nm RMS]")
    left.legend(fontsize=8)
    right.semilogy(budget.separation_lambda_d, budget.contrast)
    right.set_xlabel("separation [lambda/D]")
    right.set_ylabel("analytic raw contrast")
    right.grid(True, which="both", alpha=0.3)
    figure.suptitle(f"{budget.system.name} in {budget.scenario.name}", fontsize=10)
    return save_figure(figure, path)
