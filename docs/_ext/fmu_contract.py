"""Sphinx extension: the FMU variable tables, generated from :mod:`fogcompass.fmu.contract`.

Two directives, for reStructuredText pages:

``.. fmu-overview::``
    The one-line-per-FMU table of :func:`fogcompass.fmu.contract.markdown_table` (parameters,
    inputs, outputs with units and allowed strings).
``.. fmu-variables:: NAME``
    Every variable of the FMU ``NAME`` (a key of :data:`fogcompass.fmu.contract.CONTRACTS`): name,
    type, causality, start value, unit, min/max, allowed strings and description, in
    value-reference order.

Nothing about the variables is written in the docs sources; a variable added to the contract
appears on the next build.
"""

from __future__ import annotations

from docutils.parsers.rst import Directive, directives
from docutils.statemachine import StringList

from fogcompass.fmu import contract

#: the columns of :class:`FmuVariables`, in order
COLUMNS = ("name", "type", "causality", "start", "unit", "min / max", "allowed values", "description")


def _literal(text: str) -> str:
    """``text`` as an inline literal (a space-padded literal cannot hold leading/trailing spaces)."""
    return f"``{text}``" if text.strip() == text and text else repr(text)


def _escape(text: str) -> str:
    """Plain ``text`` safe inside a reStructuredText paragraph (markup characters escaped)."""
    for ch in ("\\", "*", "`", "|", "_"):
        text = text.replace(ch, "\\" + ch)
    return text


def variable_rows(name: str) -> list[list[str]]:
    """The rows (reStructuredText cell texts, :data:`COLUMNS`) of the FMU ``name``'s variables."""
    try:
        table = contract.CONTRACTS[name]
    except KeyError:
        raise ValueError(f"FMU {name!r} is not in fogcompass.fmu.contract.CONTRACTS "
                         f"(expected one of {', '.join(contract.CONTRACTS)})") from None
    rows = []
    for v in table:
        lo = "" if v.min is None else contract.format_value(v.min)
        hi = "" if v.max is None else contract.format_value(v.max)
        rng = f"{lo} .. {hi}" if (lo or hi) else ""
        rows.append([
            _literal(v.name),
            v.kind,
            v.causality + (" (initial exact)" if v.initial_exact else ""),
            (_literal(v.start) if v.start else "(empty)") if isinstance(v.start, str)
            else _literal(contract.format_value(v.start)),
            _literal(v.unit) if v.unit else "",
            rng,
            ", ".join(_literal(c) for c in v.choices) if v.choices else "",
            _escape(v.description),
        ])
    return rows


def list_table(header: list[str] | tuple[str, ...], rows: list[list[str]], widths: str = "auto") -> list[str]:
    """A ``list-table`` directive (reStructuredText lines) of ``header`` and ``rows``."""
    lines = [".. list-table::", "   :header-rows: 1", f"   :widths: {widths}", ""]
    for row in [list(header), *rows]:
        lines.append(f"   * - {row[0] or ' '}")
        lines += [f"     - {cell or ' '}" for cell in row[1:]]
    return lines


def overview_rows() -> tuple[list[str], list[list[str]]]:
    """The header and rows of :func:`fogcompass.fmu.contract.markdown_table`, as reStructuredText cells."""
    lines = contract.markdown_table().split("\n")
    cells = []
    for line in lines:
        if set(line) <= set("|-"):  # the Markdown header separator
            continue
        parts = line.replace("\\|", "\0").strip().strip("|").split("|")
        cells.append([p.strip().replace("\0", "|").replace("`", "``") for p in parts])
    return cells[0], [[c if c != "—" else "" for c in row] for row in cells[1:]]


class _TableDirective(Directive):
    """Parse generated reStructuredText lines in place."""

    def _parse(self, lines: list[str]):
        from docutils import nodes

        container = nodes.container()
        self.state.nested_parse(StringList(lines, source=f"<{self.name} directive>"), self.content_offset,
                                container)
        return container.children


class FmuOverview(_TableDirective):
    """``.. fmu-overview::``: the table of :func:`fogcompass.fmu.contract.markdown_table`."""

    has_content = False

    def run(self):
        header, rows = overview_rows()
        return self._parse(list_table(header, rows, "10 40 25 25"))


class FmuVariables(_TableDirective):
    """``.. fmu-variables:: NAME``: every variable of one FMU of the contract."""

    required_arguments = 1
    has_content = False
    option_spec = {"class": directives.class_option}

    def run(self):
        try:
            rows = variable_rows(self.arguments[0])
        except ValueError as exc:
            raise self.error(str(exc)) from None
        return self._parse(list_table(COLUMNS, rows, "18 7 10 10 9 12 14 20"))


def setup(app):
    app.add_directive("fmu-overview", FmuOverview)
    app.add_directive("fmu-variables", FmuVariables)
    return {"parallel_read_safe": True, "parallel_write_safe": True, "version": "1"}
