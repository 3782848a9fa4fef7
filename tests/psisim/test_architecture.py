"""What the layout promises (issue 28): no module of psisim reads or sets another object's private
attribute, the products need nothing of the command line, and a run's request is kept and read
back without it."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from psisim.request import RunRequest

PSISIM = Path(__file__).resolve().parents[2] / "psisim"
#: The one private attribute psisim reads, with the comment that says why: HCIPy's layer keeps
#: its whole-pixel screen nowhere public (psisim/disturbances/atmosphere.py).
ALLOWED = {("disturbances/atmosphere.py", "layer._achromatic_screen")}


def _private_accesses(path: Path) -> list[str]:
    """``x._name`` in a module where ``x`` is not ``self`` or ``cls`` (dunders aside)."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if not isinstance(node, ast.Attribute) or not node.attr.startswith("_"):
            continue
        if node.attr.startswith("__"):
            continue
        owner = node.value
        if isinstance(owner, ast.Name) and owner.id in ("self", "cls"):
            continue
        found.append(f"{ast.unparse(owner)}.{node.attr}")
    return found


def test_no_module_of_psisim_touches_another_objects_private_attributes():
    offending = [
        (str(path.relative_to(PSISIM)), access)
        for path in sorted(PSISIM.rglob("*.py"))
        for access in _private_accesses(path)
    ]
    assert set(offending) <= ALLOWED, sorted(set(offending) - ALLOWED)
    assert set(offending) == ALLOWED  # the exception is still there, and still the only one


def test_the_products_import_nothing_of_the_command_line():
    code = (
        "import sys, psisim.products.run, psisim.products.results, psisim.products.exposures, "
        "psisim.products.report_section, psisim.products.figures; "
        "print([m for m in sys.modules if m.startswith('psisim.cli')])"
    )
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    )
    assert result.stdout.strip() == "[]"


@pytest.mark.parametrize(
    ("command", "expected"),
    [
        (
            ["psisim", "run", "--system", "keck2", "--set", "wfs.pupil_px=32", "--duration=2"],
            RunRequest("keck2", ("wfs.pupil_px=32",), None, 2.0, None),
        ),
        (
            ["psisim", "run", "--out", "x", "--seed", "3", "--set=a=1", "--scenario", "s"],
            RunRequest("psi-red", ("a=1",), "s", None, 3),
        ),
    ],
)
def test_a_recorded_command_reads_back_as_its_request(command, expected):
    """Records from before ``request`` was kept give theirs from their command line."""
    assert RunRequest.from_command(command) == expected
    assert RunRequest.from_dict(expected.to_dict()) == expected


def test_a_truncated_command_is_refused():
    with pytest.raises(ValueError, match="--seed without a value"):
        RunRequest.from_command(["psisim", "run", "--seed"])
