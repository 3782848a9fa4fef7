"""The first-order design of a system: DM, relay, WFS path and requirement checks, as one result
and as the rows that ``psidesign relay`` prints.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from psidesign.definitions.system import System, load_system
from psidesign.errors import DesignError
from psidesign.first_order.optics import plate_scale
from psidesign.first_order.relay import (
    DMDesign,
    RelayDesign,
    design_dm,
    design_ellipse,
    is_telecentric,
)
from psidesign.first_order.requirements import RequirementCheck, check_requirements
from psidesign.first_order.wfs import WFSDesign, design_wfs
from psidesign.tables import Row


@dataclass(frozen=True)
class FirstOrderDesign:
    """Everything ``psidesign relay`` computes for one system."""

    system: System
    dm: DMDesign | None
    relay: RelayDesign | None
    wfs: WFSDesign | None
    requirements: list[RequirementCheck]


def design_first_order(system: System) -> FirstOrderDesign:
    """Compute the first-order design of a system definition."""
    dm = design_dm(system)
    relay = design_ellipse(system, dm)
    wfs = design_wfs(system, relay)
    checks = check_requirements(system, dm, relay, wfs, _compared_system(system))
    return FirstOrderDesign(system, dm, relay, wfs, checks)


def _compared_system(system: System) -> System | None:
    """The system whose warm surfaces the definition must have fewer of, if it names one."""
    name = system.requirements.fewer_warm_surfaces_than
    if name is None:
        return None
    if name == system.name:
        raise DesignError(
            f"{system.source}: [requirements] fewer_warm_surfaces_than = {name!r} names the "
            "system itself"
        )
    return load_system(name)


class _Part:
    """Builds the rows of one part of the design.

    When the definition lacks the part, every row is present with the value None and one note
    saying what is missing, so that the JSON keys are the same for every system; a single missing
    value within a present part gets its own ``missing`` note.
    """

    def __init__(self, section: str, absent: str = ""):
        self.section, self.absent = section, absent

    def row(self, quantity, key, value, unit="", note="", missing="not in the definition"):
        if self.absent:
            return Row(self.section, quantity, key, None, unit, self.absent)
        if value is None:
            return Row(self.section, quantity, key, None, unit, missing)
        return Row(self.section, quantity, key, value, unit, note)


def _f(f_number: float) -> str:
    return f"f/{f_number:g}"


def relay_rows(design: FirstOrderDesign) -> list[Row]:
    """The rows of ``psidesign relay``: every quantity with its JSON key and unit."""
    return [
        *_telescope_rows(design),
        *_dm_rows(design),
        *_relay_rows(design),
        *_focal_plane_rows(design),
        *_wfs_rows(design),
    ]


def _telescope_rows(design: FirstOrderDesign) -> list[Row]:
    telescope = design.system.telescope
    part = _Part("telescope")
    telecentric = math.isinf(telescope.exit_pupil_distance.value)
    return [
        part.row("telescope", "telescope", telescope.name),
        part.row("diameter", "telescope_diameter_m", telescope.diameter, "m"),
        part.row("f-number", "telescope_f_number", telescope.f_number),
        part.row(
            "exit pupil distance before the focus",
            "exit_pupil_distance_m",
            telescope.exit_pupil_distance,
            "m",
            "telecentric (at infinity)" if telecentric else "",
        ),
    ]


def _dm_rows(design: FirstOrderDesign) -> list[Row]:
    definition, dm = design.system.dm, design.dm
    part = _Part("DM", "" if dm is not None else "no [dm] in the definition")
    manufactured = definition and definition.actuators_manufactured
    return [
        part.row(
            "actuators used across the pupil",
            "dm_actuators_across",
            dm and dm.actuators_across,
            note=f"of {manufactured} manufactured" if manufactured else "",
        ),
        part.row(
            "actuator pitch", "dm_actuator_pitch_mm", definition and definition.actuator_pitch, "mm"
        ),
        part.row(
            "pupil diameter on the DM",
            "dm_pupil_diameter_mm",
            dm and dm.pupil_diameter,
            "mm",
            "actuators used x pitch",
            missing="needs [dm] actuator_pitch",
        ),
        part.row(
            "projected actuator pitch on M1",
            "projected_actuator_pitch_m",
            dm and dm.projected_actuator_pitch,
            "m",
            "telescope diameter / actuators across",
        ),
    ]


def _relay_rows(design: FirstOrderDesign) -> list[Row]:
    system, r = design.system, design.relay
    definition = system.relay
    if definition is None:
        absent = "no [relay] in the definition"
    else:
        absent = f"relay is '{definition.kind}': the single-ellipse first order does not apply"
    given = _Part("relay", "" if definition is not None else absent)
    part = _Part("relay", "" if r is not None else absent)
    rows = [given.row("relay kind", "relay_kind", definition and definition.kind)]
    rows += [
        part.row(
            "ellipse focal length",
            "ellipse_focal_length_mm",
            r and r.focal_length,
            "mm",
            "DM pupil diameter x input f-number (telecentric first order)",
        ),
        part.row(
            "object distance (input focus to ellipse)",
            "object_distance_mm",
            r and r.object_distance,
            "mm",
            "f (1 + 1/m)",
        ),
        part.row(
            "image distance (ellipse to output focus)",
            "image_distance_mm",
            r and r.image_distance,
            "mm",
            "f (1 + m)",
        ),
        part.row("magnification", "relay_magnification", r and r.magnification),
        part.row(
            "output f-number",
            "output_f_number",
            r and r.output_f_number,
            "",
            r and f"{_f(r.input_f_number)} -> {_f(r.output_f_number)}",
        ),
    ]
    pupil_note = size_note = focus_note = exit_note = ""
    if r is not None:
        telecentric = is_telecentric(r)
        pupil_note = (
            "back focal plane (telecentric input)"
            if telecentric
            else f"exit pupil {r.exit_pupil_distance:.4g} before the input focus"
        )
        size_note = "" if telecentric else "differs from the DM pupil: finite exit pupil"
        reference = r.reference_pupil_to_focus
        if reference is not None:
            focus_note = f"the paper quotes {reference:.4g}"
            exit_note = f"puts the {_f(r.output_f_number)} focus {reference:.4g} after the pupil"
    rows += [
        part.row(
            "pupil image distance after the ellipse",
            "pupil_image_distance_m",
            r and r.pupil_image_distance,
            "m",
            pupil_note,
        ),
        part.row(
            "pupil image diameter",
            "pupil_image_diameter_mm",
            r and r.pupil_image_diameter,
            "mm",
            size_note,
        ),
        part.row(
            "pupil image to output focus",
            "pupil_to_focus_m",
            r and r.pupil_to_focus,
            "m",
            focus_note,
        ),
        part.row(
            "published pupil to output focus",
            "reference_pupil_to_focus_m",
            r and r.reference_pupil_to_focus,
            "m",
            "the definition's [references]",
            missing="no published value in [references]",
        ),
        part.row(
            "exit pupil distance that gives the published value",
            "exit_pupil_distance_for_reference_m",
            r and r.exit_pupil_distance_for_reference,
            "m",
            exit_note,
            missing="no published value, or no real exit pupil upstream of the focus gives it",
        ),
        part.row(
            "pupil image diameter with that exit pupil",
            "pupil_image_diameter_for_reference_mm",
            r and r.pupil_image_diameter_for_reference,
            "mm",
            r and _dm_note(design),
            missing="no exit pupil gives the published value",
        ),
        given.row("design field of view", "fov_arcsec", definition and definition.fov, "arcsec"),
        part.row(
            "field diameter at the input focus", "field_diameter_mm", r and r.field_diameter, "mm"
        ),
        part.row(
            "beam footprint on the ellipse, full field",
            "beam_footprint_mm",
            r and r.beam_footprint,
            "mm",
            "one field point's beam + the field",
        ),
        given.row(
            "relay optic diameter",
            "relay_optic_diameter_mm",
            definition and definition.optic_diameter,
            "mm",
        ),
        part.row(
            "unvignetted field of view of the relay optic",
            "unvignetted_fov_arcsec",
            r and r.unvignetted_fov,
            "arcsec",
            missing="needs [relay] optic_diameter",
        ),
        Row(
            "relay",
            "division of light",
            "light_division",
            system.requirements.light_division,
            "",
            "design note: the paper's sixth requirement, stated, not computed"
            if system.requirements.light_division
            else "no [requirements] light_division",
        ),
    ]
    return rows


def _dm_note(design: FirstOrderDesign) -> str:
    """Compare a pupil image with the DM pupil (the DM sets the relay's size)."""
    return f"the DM pupil is {design.dm.pupil_diameter:.4g}"


def _focal_plane_rows(design: FirstOrderDesign) -> list[Row]:
    telescope, r, w = design.system.telescope, design.relay, design.wfs
    part = _Part("focal planes")
    scale = "arcsec/mm"
    return [
        part.row(
            f"plate scale at the telescope focus ({_f(telescope.f_number)})",
            "plate_scale_input_arcsec_per_mm",
            plate_scale(telescope.diameter, telescope.f_number),
            scale,
        ),
        part.row(
            "plate scale at the relay output focus",
            "plate_scale_output_arcsec_per_mm",
            r and plate_scale(telescope.diameter, r.output_f_number),
            scale,
            r and _f(r.output_f_number),
            missing="needs an ellipse relay",
        ),
        part.row(
            "plate scale at the pyramid tip",
            "plate_scale_wfs_arcsec_per_mm",
            w and w.plate_scale,
            scale,
            w and w.f_number and _f(w.f_number),
            missing="needs an ellipse relay and a [wfs] reimager_magnification",
        ),
    ]


def _wfs_rows(design: FirstOrderDesign) -> list[Row]:
    system, w = design.system, design.wfs
    part = _Part("WFS", "" if w is not None else "no [wfs] in the definition")
    no_detector = "no [detector] in the definition"
    no_f_number = "needs an ellipse relay and a [wfs] reimager_magnification"
    sampling_note = ""
    if w is not None and w.design_oversampling is not None:
        sampling_note = (
            f"the paper's design section quotes ~{w.design_pupil_px} px "
            f"({w.design_oversampling:.2f} px/actuator)"
        )
    rows = [
        part.row("WFS wavelength", "wfs_wavelength_um", w and w.wavelength, "um"),
        part.row(
            "f-number at the pyramid tip",
            "wfs_f_number",
            w and w.f_number,
            "",
            "relay output f-number x reimager magnification",
            missing=no_f_number,
        ),
        part.row("pyramid faces", "wfs_pyramid_faces", w and w.pyramid_faces),
        part.row(
            "pixels across each pupil image", "wfs_pupil_px", w and w.pupil_px, "", sampling_note
        ),
        part.row(
            "pixels per actuator across the pupil",
            "wfs_oversampling",
            w and w.oversampling,
            "",
            "pupil px / actuators across",
            missing="needs a [dm]",
        ),
        part.row(
            "pupil separation, centre to centre",
            "wfs_pupil_separation_px",
            w and w.pupil_separation_px,
        ),
        part.row("detector size (square)", "detector_px", w and w.detector_px, missing=no_detector),
        part.row(
            "detector pixel pitch",
            "detector_pixel_pitch_um",
            system.detector and system.detector.pixel_pitch,
            "um",
            missing=no_detector,
        ),
        part.row(
            "pupil image diameter on the detector",
            "wfs_pupil_size_mm",
            w and w.pupil_size,
            "mm",
            "pixels x pitch",
            missing=no_detector,
        ),
        part.row(
            "camera focal length",
            "wfs_camera_focal_length_mm",
            w and w.camera_focal_length,
            "mm",
            "pupil size x f-number at the pyramid tip",
            missing=f"{no_f_number}, and a [detector]",
        ),
    ]
    no_layout = no_detector if system.detector is None else "needs [wfs] pupil_separation_px"
    for faces in (4, 3):
        layout = w.layouts.get(faces) if w is not None else None
        own = "the definition's pyramid" if w is not None and faces == w.pyramid_faces else ""
        rows += [
            part.row(
                f"{faces}-sided pyramid: smallest margin to the detector edge",
                f"layout_{faces}_sided_min_margin_px",
                layout and layout.min_margin_px,
                missing=no_layout,
            ),
            part.row(
                f"{faces}-sided pyramid: smallest gap between pupils",
                f"layout_{faces}_sided_min_gap_px",
                layout and layout.min_gap_px,
                missing=no_layout,
            ),
            part.row(
                f"{faces}-sided pyramid: pupils fit on the detector",
                f"layout_{faces}_sided_fits",
                None if layout is None else layout.fits,
                note=own,
                missing=no_layout,
            ),
        ]
    return rows


def relay_json_extra(design: FirstOrderDesign) -> dict:
    """The nested JSON entries of ``psidesign relay``: system name and detector layouts."""
    layouts = {}
    for faces, layout in (design.wfs.layouts if design.wfs is not None else {}).items():
        layouts[f"{faces}-sided"] = {
            "pupil_centres_px": [[x, y] for x, y in layout.centres_px],
            "pupil_px": layout.pupil_px,
            "separation_px": layout.separation_px,
            "min_margin_px": layout.min_margin_px,
            "min_gap_px": layout.min_gap_px,
            "fits": layout.fits,
        }
    return {
        "system": design.system.name,
        "exit_pupil_at_infinity": math.isinf(design.system.telescope.exit_pupil_distance.value),
        "detector_layouts": layouts,
    }
