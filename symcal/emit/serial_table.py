"""A serial robot's parameters and verdicts as a LaTeX table (``symcal table robot.urdf --tip LINK``).

:func:`render_serial_table` takes the report of :func:`symcal.serial.analysis.analyze_robot`
(a JSON-ready dict) and renders ``templates/serial_table.tex.jinja``: one row per
transform of Eq. (1) (the base ``K_0 -> K_1``, one per joint, the tool), with the
joint (URDF name, type), the exact conditions detected in the URDF's numbers, the
encoder offset and the certified structural errors of that transform; ``‡`` marks a
§2.2 column the exact certificate removed, ``+`` the one added in its place.  A
summary gives the counts of the three paths (exact certificate, symcal's model on
the robot's geometry, the independent referee) and the position-only counts.
Every piece of user text (robot, link and joint names) goes through the template's
``latex_escape`` filter; the math is built here from the symbol registry.
"""

from __future__ import annotations

from dataclasses import dataclass

from symcal.model.parameters import Parameter
from symcal.emit.environment import Latex, latex_environment, symcal_version

__all__ = ["SERIAL_TABLE_TEMPLATE", "render_serial_table", "serial_table_record"]

SERIAL_TABLE_TEMPLATE = "serial_table.tex.jinja"


@dataclass(frozen=True)
class SerialRow:
    label: str  # plain text (escaped by the template)
    joint_name: str | None
    kind: str | None
    conditions: tuple  # of Latex
    offset: Latex | None
    structural: tuple  # of Latex


def _param(name: str, removed: set, added: set) -> Latex:
    p = Parameter.parse(name)
    mark = r"^{\ddagger}" if name in removed else (r"^{+}" if name in added else "")
    return Latex(p.latex + mark)


def _condition(d: dict) -> tuple[int, Latex]:
    """The row (transform index) of a detected condition and its LaTeX."""
    i, k = d["axes"]
    kind = d["kind"]
    if kind in ("quarter angle", "zero offset"):
        name, value = d["assumed"].split(" = ")  # a fitted constant value fixed exactly: "theta2 = 0 deg", "d3 = 0"
        p = Parameter.parse_nominal(name)
        return p.index, Latex(f"{p.nominal_latex} = " + value.replace(" deg", r"^\circ"))
    return i, _axes_condition(i, k, kind)


def _axes_condition(i: int, k: int, kind: str) -> Latex:
    if kind == "perpendicular":
        return Latex(rf"\boldsymbol{{w}}_{{{i}}} \perp \boldsymbol{{w}}_{{{k}}}")
    if kind == "parallel":
        return Latex(rf"\boldsymbol{{w}}_{{{i}}} = \boldsymbol{{w}}_{{{k}}}")
    if kind == "antiparallel":
        return Latex(rf"\boldsymbol{{w}}_{{{i}}} = -\boldsymbol{{w}}_{{{k}}}\ (\alpha_{{{i}}} = 180^\circ)")
    return Latex(rf"a_{{{i}}} = 0\ (\text{{axes {i}, {k} {'coaxial' if kind == 'coaxial' else 'meet'}}})")


def serial_table_record(rep: dict) -> dict:
    """The template's context from an :func:`~symcal.serial.analysis.analyze_robot` report."""
    n = rep["n"]
    sc = rep["serial_check"]
    removed, added = set(sc["removed"]), set(sc["added"])
    kept = set(rep["structural"]) | set(rep["encoder_offsets"])
    by_index = {}
    for name in list(rep["encoder_offsets"]) + list(rep["structural"]) + sorted(removed):
        p = Parameter.parse(name)
        by_index.setdefault(p.index, []).append(p)
    conds = {}
    for d in rep["detected"]:
        row, cond = _condition(d)
        conds.setdefault(row, []).append(cond)
    rows = []
    for j in range(n + 2):
        params = sorted(by_index.get(j, []), key=lambda p: p.sort_key)
        offset = None
        structural = []
        for p in params:
            if p.name in rep["encoder_offsets"]:
                offset = _param(p.name, removed, added)
            elif p.name in kept or p.name in removed:
                structural.append(_param(p.name, removed, added))
        if j == 0:
            label, jn, kind = f"base ({rep['base']})", None, None
        elif j <= n:
            label, jn, kind = str(j), rep["joint_names"][j - 1], rep["joints"][j - 1]
        else:
            label, jn, kind = f"tool ({rep['tip']})", None, None
        rows.append(SerialRow(label, jn, kind, tuple(conds.get(j, ())) if 1 <= j <= n else (), offset, tuple(structural)))
    c = rep["counts"]
    po = rep.get("position_only")
    # a lower bound only is not a certified count (symcal.derive.error_model.SerialCheck.certified_rank)
    exact = c["exact"] if c["exact"] is not None else Latex(rf"\geq {c['exact_lower_bound']}\text{{ (not certified)}}")
    return {
        "version": symcal_version(), "template": SERIAL_TABLE_TEMPLATE, "name": rep["name"], "base": rep["base"],
        "tip": rep["tip"], "joints": rep["joints"], "rows": rows, "n_r": rep["n_r"], "n_p": rep["n_p"],
        "expected": c["expected"], "exact": exact, "symcal": c["symcal"], "referee": c["referee"],
        "agree": rep["rank_check"]["agree"], "has_removed": bool(removed), "has_added": bool(added),
        "angle_tol": Latex(_sci(rep["tolerances"]["angle_rad"])), "length_tol": Latex(_sci(rep["tolerances"]["length_m"])),
        "position_only": None if po is None else {
            "target": Latex(", ".join(_num(x) for x in po["target"])), "symcal": po["symcal"], "referee": po["referee"],
            "expected": po["expected_off_axis"], "on_last": rep["n"] in po["on_axes"]},
        "configurations": rep["rank_check"]["configurations"],
    }


def _num(x: float) -> str:
    return f"{x:g}"


def _sci(x: float) -> str:
    m, e = f"{x:.1e}".split("e")
    return rf"{m} \times 10^{{{int(e)}}}"


def render_serial_table(rep: dict, body_only: bool = False) -> str:
    """LaTeX of a serial robot's parameters and verdicts (a standalone pdflatex document,
    or with ``body_only`` the table for ``\\input``; it then needs amsmath, amssymb,
    array, booktabs, longtable).  Deterministic."""
    return latex_environment().get_template(SERIAL_TABLE_TEMPLATE).render(t=serial_table_record(rep), body_only=body_only)
