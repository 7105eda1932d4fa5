"""Sphinx configuration of the fogcompass documentation.

Build (from the repository root, offline)::

    .venv/bin/python -m sphinx -W --keep-going -n -b html docs docs/_build/html

``tests/test_docs.py`` runs the same build with warnings as errors.
"""

from __future__ import annotations

import pathlib
import sys

import fogcompass

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))  # the local extension fmu_contract (docs/_ext), not a package

project = "fogcompass"
author = "the fogcompass authors"
copyright = "2026, the fogcompass authors"
release = version = fogcompass.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "numpydoc",
    "sphinx.ext.intersphinx",
    "sphinx.ext.mathjax",
    "myst_parser",
    "fmu_contract",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "_inventories", "_templates", "_ext", "Thumbs.db", ".DS_Store"]
templates_path = ["_templates"]
html_theme = "alabaster"
html_static_path: list[str] = []
html_theme_options = {"page_width": "1100px", "body_max_width": "none"}

# numpy-style docstrings through numpydoc: the parameter types stay text (they carry shapes and
# units: "(n, 3) ndarray [rad/s]"), so nitpicky mode checks the signatures and the explicit roles
numpydoc_show_class_members = False
numpydoc_xref_param_type = False
numpydoc_validation_checks: set[str] = set()

autosummary_generate = True
autosummary_imported_members = False
autodoc_default_options = {"members": True, "undoc-members": True, "ignore-module-all": True,
                           "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "signature"
autodoc_preserve_defaults = True

myst_enable_extensions = ["colon_fence", "deflist", "dollarmath"]
myst_heading_anchors = 3

# Intersphinx, offline: every inventory is a local file (docs/_inventories/README.md says where each
# comes from), so the build never touches the network; the URL is where the links point.
# fmpy publishes no Sphinx inventory (its site is MkDocs): ours links fmpy's names to their source
# lines in FMPy's repository at the installed release's tag (docs/_inventories/make_inventories.py).
_INV = HERE / "_inventories"
_FMPY_VERSION = "0.3.32"  # the release fmpy.inv was generated from (its header says the same)
intersphinx_mapping = {
    "python": ("https://docs.python.org/3.11/", str(_INV / "python.inv")),
    "numpy": ("https://numpy.org/doc/stable/", str(_INV / "numpy.inv")),
    "scipy": ("https://docs.scipy.org/doc/scipy-1.10.1/", str(_INV / "scipy.inv")),
    "fmpy": (f"https://github.com/CATIA-Systems/FMPy/blob/v{_FMPY_VERSION}/src/", str(_INV / "fmpy.inv")),
}
intersphinx_timeout = 1

nitpicky = True
# the only targets left unresolved on purpose: pythonfmu and pyserial publish no inventory that is
# available offline (pyserial's is on its web site only, pythonfmu has none)
nitpick_ignore_regex = [("py:.*", r"pythonfmu(\..*)?"), ("py:.*", r"serial(\..*)?"),
                        # private classes named in type hints are not documented (not API)
                        ("py:class", r"fogcompass(\.\w+)*\._\w+")]
# a numpy-style References section is a bibliography: its entries need not be cited in the text
suppress_warnings = ["ref.citation", "ref.footnote",
                     # the builtin ``type`` in hints such as ``type[Source]`` also matches the documented
                     # attributes named ``type`` (FieldSpec.type, ...) in the fuzzy search; it is the builtin
                     "ref.python"]

# names written the way the code imports them, resolved to where their documentation is
_ALIASES = {
    "np": "numpy",
    "numpy.random.bit_generator.SeedSequence": "numpy.random.SeedSequence",
    "numpy.random._generator.Generator": "numpy.random.Generator",
    "concurrent.futures.process.ProcessPoolExecutor": "concurrent.futures.ProcessPoolExecutor",
}


def _resolve_alias(app, env, node, contnode):
    """Resolve a reference whose target starts with an alias of :data:`_ALIASES` under its real name."""
    target = node.get("reftarget", "")
    for alias, real in _ALIASES.items():
        if target == alias or target.startswith(alias + "."):
            from sphinx.ext import intersphinx

            node["reftarget"] = real + target[len(alias):]
            return intersphinx.missing_reference(app, env, node, contnode)
    return None


from sphinx.transforms import SphinxTransform  # noqa: E402


class DocstringSectionsAreNotLabels(SphinxTransform):
    """Keep the sections of a module docstring (``References``, ...) out of the global labels.

    A Markdown page that renders a module docstring (``automodule`` in an ``eval-rst`` block) gets
    that docstring's section titles as explicit names, so two such pages would both define the
    label ``references``; the sections stay linkable inside their page.  Runs before the domains
    collect the labels (priority 850).
    """

    default_priority = 840

    def apply(self, **kwargs):
        from docutils import nodes

        for section in self.document.findall(nodes.section):
            if "docstring of " in (section.get("source") or section.source or ""):
                for name in section["names"]:
                    self.document.nametypes[name] = False


def setup(app):
    app.connect("missing-reference", _resolve_alias, priority=400)
    app.add_transform(DocstringSectionsAreNotLabels)
