"""The f/60 reimager and the pupil images on the 512x512 detector (sections 2.3 and 3.1)."""

import itertools
import math

import astropy.units as u
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from psidesign.definitions.system import load_system
from psidesign.errors import DesignError
from psidesign.first_order.design import design_first_order
from psidesign.first_order.wfs import pupil_layout


@pytest.fixture(scope="module")
def wfs():
    return design_first_order(load_system("psi-red")).wfs


def test_reimager_and_sampling(wfs):
    assert wfs.f_number == pytest.approx(60.0)
    assert wfs.pupil_px == 156
    assert wfs.oversampling == pytest.approx(1.30)
    assert wfs.design_pupil_px == 196
    assert wfs.design_oversampling == pytest.approx(196 / 120)
    assert wfs.plate_scale.to_value(u.arcsec / u.mm) == pytest.approx(0.458366 / 4, rel=1e-5)


def test_pupil_size_and_camera_focal_length(wfs):
    # 156 px x 24 um = 3.744 mm; a pupil of that size behind an f/60 focus needs f = 60 x 3.744 mm.
    assert wfs.pupil_size.to_value(u.mm) == pytest.approx(3.744)
    assert wfs.camera_focal_length.to_value(u.mm) == pytest.approx(224.64)


def test_four_sided_layout_on_512_pixels(wfs):
    layout = wfs.layouts[4]
    assert sorted(layout.centres_px) == [(139, 139), (139, 373), (373, 139), (373, 373)]
    assert layout.min_margin_px == pytest.approx(61.0)
    assert layout.min_gap_px == pytest.approx(78.0)
    assert layout.fits


def test_three_sided_layout_on_512_pixels(wfs):
    layout = wfs.layouts[3]
    for a, b in itertools.combinations(layout.centres_px, 2):
        assert math.dist(a, b) == pytest.approx(234.0)
    xs = [x for x, _ in layout.centres_px]
    ys = [y for _, y in layout.centres_px]
    r = 78
    # Bounding box of the pupils centred on the detector.
    assert (min(xs) - r + max(xs) + r) / 2 == pytest.approx(256.0)
    assert (min(ys) - r + max(ys) + r) / 2 == pytest.approx(256.0)
    assert layout.min_gap_px == pytest.approx(78.0)
    assert layout.min_margin_px == pytest.approx(256 - 117 - 78)
    assert layout.fits


@given(
    st.sampled_from([3, 4]),
    st.integers(10, 300),
    st.integers(10, 400),
    st.integers(64, 1024),
)
def test_layout_fits_exactly_when_pupils_stay_apart_and_on_the_detector(faces, pupil, sep, size):
    layout = pupil_layout(faces, pupil, sep, size)
    # Exactly on a boundary the answer is decided by round-off in the triangle's coordinates.
    assume(abs(layout.min_margin_px) > 1e-6 and abs(layout.min_gap_px) > 1e-6)
    inside = all(pupil / 2 <= c <= size - pupil / 2 for centre in layout.centres_px for c in centre)
    apart = sep >= pupil
    assert layout.fits == (inside and apart)


def test_a_layout_that_cannot_fit_is_refused():
    with pytest.raises(DesignError, match=r"pupil_px = 240.*do not fit on the 512x512 detector"):
        design_first_order(load_system("psi-red", ["wfs.pupil_px=240"]))
    with pytest.raises(DesignError, match="do not fit"):
        design_first_order(load_system("psi-red", ["wfs.pupil_separation_px=400"]))


def test_the_design_sections_196_px_fits_with_the_same_separation():
    wfs = design_first_order(load_system("psi-red", ["wfs.pupil_px=196"])).wfs
    assert wfs.layouts[4].min_gap_px == pytest.approx(38.0)
    assert wfs.layouts[4].min_margin_px == pytest.approx(41.0)
    assert wfs.oversampling == pytest.approx(196 / 120)
