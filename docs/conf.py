"""Sphinx configuration of the PSI-Red design toolkit's documentation (`make docs`)."""

from __future__ import annotations

import importlib
import pkgutil
from pathlib import Path

import psidesign

project = "PSI-Red design toolkit"
author = "The PSI-Red design toolkit developers"
release = version = psidesign.__version__

extensions = [
    "myst_parser",
    "numpydoc",
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
]
myst_enable_extensions = ["dollarmath", "amsmath"]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build"]
default_role = "py:obj"  # `psisim.engines.loop.Loop` links where it resolves
autodoc_member_order = "bysource"
autodoc_default_options = {"members": True, "show-inheritance": True}
numpydoc_show_class_members = False
numpydoc_validation_checks = set()
html_theme = "alabaster"
html_static_path: list[str] = []

API = Path(__file__).parent / "api"


def _modules(package) -> list[str]:
    """Every module of a package, in order."""
    names = [package.__name__]
    for info in pkgutil.walk_packages(package.__path__, package.__name__ + "."):
        if not info.name.endswith("__main__"):
            names.append(info.name)
    return sorted(names)


def write_api_pages(app) -> None:
    """One page per module of psidesign and psisim (made at every build: none goes missing)."""
    API.mkdir(exist_ok=True)
    entries = []
    for package in ("psidesign", "psisim"):
        for name in _modules(importlib.import_module(package)):
            entries.append(name)
            page = f"{name}\n{'=' * len(name)}\n\n.. automodule:: {name}\n"
            path = API / f"{name}.rst"
            if not path.exists() or path.read_text() != page:
                path.write_text(page)
    index = "API reference\n=============\n\nThe docstrings of every module.\n\n"
    index += ".. toctree::\n   :maxdepth: 1\n\n" + "".join(f"   {name}\n" for name in entries)
    path = API / "index.rst"
    if not path.exists() or path.read_text() != index:
        path.write_text(index)


def escape_bars(app, what, name, obj, options, lines) -> None:
    """Docstrings write absolute values as |x| (plain text, read in a terminal too), which
    reStructuredText would take for substitutions: escape them."""
    lines[:] = [line.replace("|", "\\|") for line in lines]


def setup(app):
    app.connect("builder-inited", write_api_pages)
    app.connect("autodoc-process-docstring", escape_bars)
