"""Rendering of result rows as a terminal table, CSV, Markdown or JSON.

A command builds a list of `Row` (one quantity each, with the JSON key and the unit it is reported
in) and hands it here; the numbers are never re-typed by a format.
"""

from __future__ import annotations

import html
import io
import json
import math
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import astropy.units as u
from astropy.table import Table

FORMATS = ("table", "json", "csv", "markdown")


@dataclass(frozen=True)
class Row:
    """One reported quantity.

    Attributes
    ----------
    section : str
        The part of the design it belongs to ("DM", "relay", ...).
    quantity : str
        What it is, in words.
    key : str
        Its JSON key, which names the unit (``dm_pupil_diameter_mm``).
    value : Quantity, float, int, bool, str or None
        None when the definition lacks the part it belongs to.
    unit : str
        The unit it is reported in ("" for counts and ratios).
    note : str
        Where the value comes from, what it is compared with, or why it is missing.
    """

    section: str
    quantity: str
    key: str
    value: Any
    unit: str = ""
    note: str = ""

    def magnitude(self):
        """The value as a plain number in ``unit`` (or the value itself when it has no unit)."""
        if isinstance(self.value, u.Quantity):
            return float(self.value.to_value(self.unit or u.dimensionless_unscaled))
        return self.value

    def number(self):
        """The value for JSON: `magnitude`, with None for a missing or non-finite value."""
        value = self.magnitude()
        if isinstance(value, float) and not math.isfinite(value):
            return None
        return value


def counted(count: int, noun: str) -> str:
    """``1 run``, ``3 runs``: a count with its noun in the right number."""
    return f"{count} {noun}{'' if count == 1 else 's'}"


def _display(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return "inf" if math.isinf(value) else f"{value:.4g}"
    return str(value)


def _exact(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _table(columns: dict[str, Sequence[str]]) -> Table:
    return Table(
        {name: list(values) for name, values in columns.items()}, dtype=[str] * len(columns)
    )


#: The width a terminal table fits in: its columns wrap at spaces to fit (a word, a number, is
#: never cut); the markdown, csv and json formats keep every cell on one line.
TABLE_WIDTH = 100
#: The narrowest a wrapped column is made (unless its longest word is wider).
_NARROWEST = 12


def _aligned(columns: dict[str, Sequence[str]], right_aligned: Sequence[str]) -> str:
    """Columns as aligned text tables of at most `TABLE_WIDTH` characters where the words allow:
    names, a rule of dashes, then the rows, the widest columns wrapped first. Columns too many to
    fit even so are shown in blocks, one after the other, each with the leading text columns (the
    rows' names) again."""
    names = list(columns)
    leading = names[: next((i for i, n in enumerate(names) if n in right_aligned), len(names))]
    leading = leading[:-1] if leading == names else leading  # a table of text alone: one block
    widths = {n: max([len(n), *(len(cell) for cell in columns[n])]) for n in names}
    narrowest = {
        n: max([min(_NARROWEST, widths[n]), *(len(w) for c in [n, *columns[n]] for w in c.split())])
        for n in names
    }
    blocks, block = [], []
    for name in (n for n in names if n not in leading):
        if block and sum(narrowest[n] + 1 for n in [*leading, *block, name]) - 1 > TABLE_WIDTH:
            blocks.append(block)
            block = []
        block.append(name)
    blocks.append(block)
    return "\n\n".join(
        _aligned_block(
            {n: columns[n] for n in [*leading, *block]}, right_aligned, widths, narrowest
        )
        for block in blocks
    )


def _aligned_block(columns: dict, right_aligned: Sequence[str], natural: dict, narrowest: dict):
    """One block of `_aligned`: its columns shrunk from their ``natural`` widths, the widest
    first, to fit `TABLE_WIDTH`, no column below its ``narrowest``."""
    names = list(columns)
    widths = {n: natural[n] for n in names}
    while sum(widths.values()) + len(names) - 1 > TABLE_WIDTH:
        widest = max((n for n in names if widths[n] > narrowest[n]), key=widths.get, default=None)
        if widest is None:
            break  # every column as narrow as its words: wider than asked, never cut
        widths[widest] -= 1

    def wrap(text: str, width: int) -> list[str]:
        return textwrap.wrap(text, width, break_long_words=False, break_on_hyphens=False) or [""]

    def lines(cells) -> list[str]:
        wrapped = {n: wrap(cell, widths[n]) for n, cell in zip(names, cells, strict=True)}
        return [
            " ".join(
                (parts[i] if i < len(parts) else "").rjust(widths[n])
                if n in right_aligned
                else (parts[i] if i < len(parts) else "").ljust(widths[n])
                for n, parts in wrapped.items()
            ).rstrip()
            for i in range(max(len(parts) for parts in wrapped.values()))
        ]

    rule = " ".join("-" * widths[n] for n in names)
    rows = [line for cells in zip(*columns.values(), strict=True) for line in lines(cells)]
    return "\n".join([*lines(names), rule, *rows])


def _markdown(columns: dict[str, Sequence[str]]) -> str:
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for cells in zip(*columns.values(), strict=True):
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return "\n".join(lines)


def render(
    rows: Sequence[Row], fmt: str, *, checks: Sequence = (), extra: dict | None = None
) -> str:
    """Render rows (and requirement checks) in one of `FORMATS`.

    Parameters
    ----------
    rows : sequence of Row
    fmt : str
        One of `FORMATS`.
    checks : sequence of RequirementCheck
        Reported as a second table (table, markdown), as rows of section ``requirements`` (csv) or
        as the ``requirements`` list (json).
    extra : dict, optional
        Further JSON-only entries (nested objects such as detector layouts).
    """
    if fmt == "json":
        document = {row.key: row.number() for row in rows}
        document.update(extra or {})
        document["requirements"] = [
            {
                "name": c.name,
                "required": c.required,
                "achieved": c.achieved,
                "unit": c.unit,
                "passed": c.passed,
            }
            for c in checks
        ]
        return json.dumps(document, indent=2, allow_nan=False)
    if fmt == "csv":
        all_rows = [*rows] + [
            Row(
                "requirements",
                c.name,
                "",
                c.achieved,
                c.unit,
                f"required {c.required}: {'pass' if c.passed else 'FAIL'}",
            )
            for c in checks
        ]
        columns = {
            "section": [r.section for r in all_rows],
            "quantity": [r.quantity for r in all_rows],
            "key": [r.key for r in all_rows],
            "value": [_exact(r.magnitude()) for r in all_rows],
            "unit": [r.unit for r in all_rows],
            "note": [r.note for r in all_rows],
        }
        buffer = io.StringIO()
        _table(columns).write(buffer, format="ascii.csv")
        return buffer.getvalue().rstrip("\n")
    if fmt not in ("table", "markdown"):
        raise ValueError(f"unknown format {fmt!r}")  # the CLI offers only FORMATS
    design, requirements = row_columns(rows), check_columns(checks)
    if fmt == "markdown":
        parts = [_markdown(design)]
        if checks:
            parts.append(_markdown(requirements))
        return "\n\n".join(parts)
    parts = [_aligned(design, ["value"])]
    if checks:
        parts.append(_aligned(requirements, ["achieved"]))
    return "\n\n".join(parts)


def row_columns(rows: Sequence[Row]) -> dict[str, list[str]]:
    """Rows as the displayed columns of the terminal, Markdown and HTML tables."""
    return {
        "section": [r.section for r in rows],
        "quantity": [r.quantity for r in rows],
        "value": [_display(r.magnitude()) for r in rows],
        "unit": [r.unit for r in rows],
        "note": [r.note for r in rows],
    }


def check_columns(checks: Sequence) -> dict[str, list[str]]:
    """Requirement checks as displayed columns: requirement, required, achieved, result."""
    return {
        "requirement": [c.name for c in checks],
        "required": [c.required for c in checks],
        "achieved": [f"{_display(c.achieved)} {c.unit}" for c in checks],
        "result": ["pass" if c.passed else "FAIL" for c in checks],
    }


TABLE_FORMATS = ("table", "json", "csv", "markdown", "latex", "html")
_LATEX_SPECIAL = {
    "\\": r"\textbackslash{}",
    "%": r"\%",
    "_": r"\_",
    "&": r"\&",
    "#": r"\#",
    "$": r"\$",
    "^": r"\^{}",
    "{": r"\{",
    "}": r"\}",
    "~": r"\~{}",
}


def _latex_escape(text: str) -> str:
    return "".join(_LATEX_SPECIAL.get(character, character) for character in text)


def formatted_columns(table: Table) -> dict[str, list[str]]:
    """Each column as the strings its ``format`` gives."""
    return {
        name: [cell.strip() for cell in table[name].pformat(show_name=False, max_lines=-1)]
        for name in table.colnames
    }


def render_tables(tables: Sequence[Table], fmt: str) -> str:
    """Render titled astropy Tables (title in ``meta["title"]``) in one of `TABLE_FORMATS`
    other than json.

    Every format but html gives one block per table, separated by a blank line, and each block
    parses back on its own with `astropy.table.Table.read` (csv: header and rows only, at full
    precision; latex: the title is the caption). html is one document with a heading and a
    table per table.
    """
    blocks = []
    for table in tables:
        title = table.meta.get("title", "")
        if fmt == "table":
            numbers = [name for name in table.colnames if table[name].dtype.kind in "iuf"]
            heading = textwrap.fill(title, TABLE_WIDTH)
            blocks.append(heading + "\n" + _aligned(formatted_columns(table), numbers))
        elif fmt == "markdown":
            blocks.append(f"**{title}**\n\n" + _markdown(formatted_columns(table)))
        elif fmt == "csv":
            # No title line: astropy's CSV reader takes a leading '#' line for the header.
            plain = table.copy()
            plain.meta = {}
            for column in plain.itercols():
                column.format = None  # full precision for machines
            buffer = io.StringIO()
            plain.write(buffer, format="ascii.csv")
            blocks.append(buffer.getvalue().rstrip("\n"))
        elif fmt == "latex":
            columns = formatted_columns(table)
            escaped = Table(
                {_latex_escape(k): [_latex_escape(v) for v in c] for k, c in columns.items()},
                dtype=[str] * len(columns),
            )
            buffer = io.StringIO()
            escaped.write(buffer, format="ascii.latex", latexdict={"caption": _latex_escape(title)})
            blocks.append(buffer.getvalue().rstrip("\n"))
        elif fmt == "html":
            buffer = io.StringIO()
            table.write(buffer, format="ascii.html")
            document = buffer.getvalue()
            body = document[document.index("<table>") : document.index("</table>") + 8]
            blocks.append(f"<h2>{html.escape(title)}</h2>\n{body}")
        else:
            raise ValueError(f"unknown format {fmt!r}")  # the CLI offers only TABLE_FORMATS
    if fmt == "html":
        return (
            '<!DOCTYPE html>\n<html lang="en">\n<head><meta charset="utf-8"><title>'
            f"{html.escape(tables[0].meta.get('title', ''))}</title></head>\n<body>\n"
            + "\n".join(blocks)
            + "\n</body>\n</html>"
        )
    return "\n\n".join(blocks)
