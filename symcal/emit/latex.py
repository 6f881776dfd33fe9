"""The paper's Table 1 as LaTeX: conditions, wrenches, encoder offset, structural errors.

:func:`table_record` turns derivation results into a small typed record
(:class:`TableRecord`); :func:`render_table` hands it to
``templates/table.tex.jinja``.  All math comes from the symbol registry
(:attr:`~symcal.model.parameters.Parameter.latex`) or ``sympy.latex``; every piece of
user text (mechanism, limb names, a title) stays plain text in the record and is
escaped by the template's ``latex_escape`` filter.

Marks, as in the paper and beyond it:

* red — unidentifiable by the exact zero-virtual-work test of Eq. (13);
* blue with † — passes Eq. (13) but is linearly dependent over the mechanism's
  motion (:func:`symcal.rank.true_rank.true_rank`, ``LimbRank.dependent``);
* ‡ — a §2.2 column that symcal's exact rank certificate of the serial chain
  finds dependent (``SerialCheck.removed``), + — the column added in its place
  (``SerialCheck.added``).

>>> from symcal.model.mechanisms import catalog_mechanism
>>> from symcal.derive.identifiability import analyze_mechanism
>>> rec = table_record(analyze_mechanism(catalog_mechanism("3-RPS")))
>>> limb = rec.limbs[0]
>>> limb.copies, len(limb.structural), [e.name for e in limb.structural if e.status == "unidentifiable"]
(3, 19, ['dtheta2', 'dalpha2', 'dbeta2', 'dalpha3', 'dalpha4'])
>>> rec.non_redundant, rec.eq18
(60, 45)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import sympy as sp

from symcal.derive.identifiability import LimbAnalysis, MechanismAnalysis, analyze_limb
from symcal.model.limbs import JOINT_LETTERS, Limb
from symcal.model.parameters import Parameter
from symcal.rank.report import parameter_verdicts
from symcal.emit.environment import Latex, latex_environment, symcal_version

__all__ = ["render_table", "table_record", "TableRecord", "LimbRecord", "ErrorEntry", "TEMPLATE"]

TEMPLATE = "table.tex.jinja"

#: Status of an error parameter -> the LaTeX macro the template wraps it in
#: (the macros are defined once, in the template).
STYLE = {
    "identifiable": Latex(r"\symcalok"),
    "unidentifiable": Latex(r"\symcalunid"),
    "dependent": Latex(r"\symcaldep"),
}
MARK_DEPENDENT = Latex(r"\dagger")
MARK_REMOVED = Latex(r"\ddagger")
MARK_ADDED = Latex("+")

_RELATION = {"perp": Latex(r"\perp"), "parallel": Latex("=")}
#: Above this many operations a wrench entry is printed as derived (no trigsimp).
_SIMPLIFY_OPS = 80


# ---------------------------------------------------------------------------------------
# the record
# ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ErrorEntry:
    """One error parameter as the table shows it.

    ``status`` is ``"identifiable"``, ``"unidentifiable"`` (Eq. 13) or
    ``"dependent"`` (true rank); ``style`` is its template macro and ``marks`` the
    superscripts (†, ‡, +)."""

    name: str
    latex: Latex
    status: str
    style: Latex
    marks: tuple
    removed: bool = False
    added: bool = False


@dataclass(frozen=True)
class ErrorLine:
    """The entries of one frame index ``j`` (the paper lists one line per ``j``)."""

    index: int
    entries: tuple


@dataclass(frozen=True)
class JointLetter:
    """A letter of the joint string; the actuated one is underlined (paper's R\\underline{P}S)."""

    letter: str
    actuated: bool


@dataclass(frozen=True)
class ConditionEntry:
    """``w_i ⊥ w_k`` or ``w_i = w_k``."""

    i: int
    k: int
    relation: Latex


@dataclass(frozen=True)
class WrenchEntry:
    """A unit wrench ``(force; moment)`` in ray coordinates, frame ``K_frame`` about its origin.

    ``sub`` is ``a`` (actuation, ``index`` = actuated joint) or ``c``
    (constraint, ``index`` = 1, 2, ...) as in the paper's ``ξ̂_{wa,j}``, ``ξ̂_{wc,k}``."""

    sub: Latex
    index: int
    screw_type: str
    force: tuple
    moment: tuple
    frame: int


@dataclass(frozen=True)
class RelationTerm:
    """``sign coefficient · parameter`` of a regrouping (``coefficient`` None for 1)."""

    sign: Latex
    coefficient: Latex | None
    parenthesize: bool
    parameter: Latex


@dataclass(frozen=True)
class RelationEntry:
    """A dependent parameter's regrouping (true rank): the identification-matrix
    column of ``lhs`` equals ``Σ terms`` (``exact``: at every limb configuration,
    exact in the dimensions; else numeric over the mechanism's motion).
    ``text`` holds the relation as plain text when its coefficients do not parse."""

    lhs: Latex
    terms: tuple
    text: str | None
    exact: bool
    #: Long enough to need line breaks: rendered as inline math that may break after
    #: its + and − (coefficients as ``[(numerator) / (denominator)]`` with \bigl \bigr,
    #: which, unlike \left( \right) and \frac, allow breaks), not in one ``\mbox``.
    breakable: bool = False


@dataclass(frozen=True)
class VarietyEntry:
    """A relation of the limb's variety (:mod:`symcal.derive.variety`): ``q_dependent = offset
    + Σ sign q_index``; ``offset`` is ``κ°`` (a held condition fixes it) or ``\\kappa_{b}``."""

    dependent: int
    offset: Latex
    terms: tuple  # (sign Latex, joint index)


@dataclass(frozen=True)
class LimbRecord:
    """One distinct limb definition (its copies share the row).

    ``names`` are the user's limb names (plain text); ``show_names`` is False
    when the only name is the joint string itself.  ``structural`` is the
    paper's §2.2 set (as its Table 1 lists it); the table shows ``lines``: the
    certified set (:func:`symcal.rank.report.parameter_verdicts`, the same set and
    verdicts as the readable report and the JSON), where a ``removed`` §2.2
    column appears only in the note below the row and an ``added`` one carries +.
    ``shown`` holds the offset and every entry of ``lines``."""

    names: tuple
    show_names: bool
    joints: tuple
    copies: int
    n_r: int
    n_p: int
    conditions: tuple
    wrenches: tuple
    frame: int
    offset: ErrorEntry | None
    structural: tuple
    removed: tuple
    added: tuple
    lines: tuple
    N: int
    N_p: int
    N_0: int
    eq18: int
    rank: int | None
    relations: tuple
    shown: tuple = ()
    #: Conditions held by the mechanism's closure and the relations of the variety the
    #: exact tests ran on (empty for a limb of the paper's family).
    held: tuple = ()
    variety: tuple = ()


@dataclass(frozen=True)
class RankRecord:
    """The true rank of the assembled mechanism (:class:`~symcal.rank.true_rank.TrueRank`)."""

    rank: int
    referee_rank: int
    agree: bool
    gap: Latex | None  # None: full column rank (no gap exists)
    configs: int
    precision: str
    dependent: int
    sigma_min_ratio: Latex | None = None


@dataclass(frozen=True)
class TableRecord:
    """Everything ``table.tex.jinja`` renders."""

    version: Latex
    template: Latex
    title: str | None
    mechanism: str | None
    dof: int | None
    limbs: tuple
    sum_N: int
    non_redundant: int | None
    eq18: int | None
    true_rank: RankRecord | None
    has_unidentifiable: bool
    has_dependent: bool
    has_removed: bool
    has_added: bool


# ---------------------------------------------------------------------------------------
# building it
# ---------------------------------------------------------------------------------------

def _error_latex(p: Parameter) -> Latex:
    """The registry's LaTeX of an error parameter (``\\delta d_{3}``, ``\\delta\\alpha_{2}``)."""
    return Latex(p.latex)


def _math(expr) -> Latex:
    expr = sp.sympify(expr)
    if expr.has(sp.sin, sp.cos) and sp.count_ops(expr) <= _SIMPLIFY_OPS:
        expr = sp.trigsimp(expr)
    return Latex(sp.latex(expr))


def _joints(limb: Limb) -> tuple:
    out, j = [], 1
    for letter in limb.joints:
        width = len(JOINT_LETTERS[letter])
        out.append(JointLetter(letter, limb.actuated is not None and j <= limb.actuated < j + width))
        j += width
    return tuple(out)


def _wrenches(a: LimbAnalysis) -> tuple:
    out, k = [], 0
    for w in a.wrenches.all:
        e = [_math(x) for x in w.as_exprs()]
        if w.kind == "actuation":
            sub, index = Latex("a"), a.limb.actuated
        else:
            k += 1
            sub, index = Latex("c"), k
        out.append(WrenchEntry(sub, index, w.screw_type, tuple(e[:3]), tuple(e[3:]), w.frame))
    return tuple(out)


#: Verdict status (:func:`symcal.rank.report.parameter_verdicts`) -> table status.
_TABLE_STATUS = {"unidentifiable": "unidentifiable", "dependent": "dependent", "identifiable": "identifiable",
                 "not_minimal": "identifiable", "passes": "identifiable"}


def _entry(a: LimbAnalysis, p: Parameter, dependent: set, status: str | None = None) -> ErrorEntry:
    removed = p in a.check.removed
    added = p in a.check.added
    if status is None:
        if not any(a.products[p]):
            status = "unidentifiable"
        elif p.name in dependent:
            status = "dependent"
        else:
            status = "identifiable"
    marks = ((MARK_DEPENDENT,) if status == "dependent" else ()) + ((MARK_REMOVED,) if removed else ()) + (
        (MARK_ADDED,) if added else ()
    )
    return ErrorEntry(p.name, _error_latex(p), status, STYLE[status], marks, removed, added)


#: A regrouping whose LaTeX is longer than this (characters) is typeset breakable.
BREAKABLE_RELATION = 400


def _latex(expr, names) -> str:
    return sp.latex(expr, symbol_names=names)


def _breakable_factor(expr, names) -> str:
    body = _latex(expr, names)
    return rf"\bigl({body}\bigr)" if expr.is_Add else body


def _term(coeff, parameter: Latex, first: bool, names=None, breakable: bool = False) -> RelationTerm:
    """One term of a regrouping; ``names``: LaTeX of symbols (the variety's κ); ``breakable``:
    the coefficient as ``numerator / denominator`` in \bigl( \bigr), which allows line breaks."""
    names = names or {}
    negative = coeff.could_extract_minus_sign()
    mag = -coeff if negative else coeff
    sign = Latex("-" if negative else ("" if first else "+"))
    if mag == 1:
        return RelationTerm(sign, None, False, parameter)
    if breakable:
        num, den = sp.fraction(mag)
        text = _breakable_factor(num, names)
        if den != 1:  # in brackets: the parameter multiplies the whole quotient
            text = rf"\bigl[{text}\,/\,{_breakable_factor(den, names)}\bigr]"
        return RelationTerm(sign, Latex(text), False, parameter)
    return RelationTerm(sign, Latex(_latex(mag, names)), mag.is_Add, parameter)


def _relation_length(terms) -> int:
    return sum(len(t.sign) + len(t.coefficient or "") + len(t.parameter) for t in terms)


def _relations(limb: Limb, lr) -> tuple:
    if lr is None:
        return ()
    names = {nm: sp.Symbol(nm) for nm in limb.free_nominal}
    # the variety's free angles (symcal.derive.variety: k5 for q5 = k5 - q1) print as in its relations, \kappa_{5}
    kappas = {}
    if limb.has_variety:
        from symcal.derive.variety import limb_variety

        for r in limb_variety(limb).relations:
            if r.offset_name is not None:
                kappas[sp.Symbol(r.offset_name)] = rf"\kappa_{{{r.dependent}}}"
    out = []
    for dep in lr.dependencies:
        lhs = _error_latex(Parameter.parse(dep.parameter))
        try:
            coeffs = []
            for kept, coeff in dep.combination.items():
                c = sp.sympify(coeff, locals=names)
                if c != 0:
                    coeffs.append((c, _error_latex(Parameter.parse(kept))))
            terms = [_term(c, par, k == 0, kappas) for k, (c, par) in enumerate(coeffs)]
            breakable = _relation_length(terms) > BREAKABLE_RELATION
            if breakable:
                terms = [_term(c, par, k == 0, kappas, breakable=True) for k, (c, par) in enumerate(coeffs)]
            entry = RelationEntry(lhs, tuple(terms), None, dep.decided == "exact", breakable)
        except (sp.SympifyError, TypeError, SyntaxError, ValueError, AttributeError):
            entry = RelationEntry(lhs, (), str(dep), dep.decided == "exact")
        out.append(entry)
    return tuple(out)


def _variety(limb) -> tuple:
    if not limb.has_variety:
        return ()
    from symcal.derive.variety import limb_variety

    out = []
    for r in limb_variety(limb).relations:
        offset = Latex(rf"{r.offset_deg}^{{\circ}}") if r.offset_name is None else Latex(rf"\kappa_{{{r.dependent}}}")
        out.append(VarietyEntry(r.dependent, offset, tuple((Latex("+" if c > 0 else "-"), a) for a, c in r.terms)))
    return tuple(out)


def _limb_record(a: LimbAnalysis, names: list, lr) -> LimbRecord:
    dependent = set(lr.dependent) if lr is not None else set()
    # the paper's §2.2 set, as its Table 1 lists it (removed columns included)
    structural = tuple(_entry(a, p, dependent) for p in a.model.structural)
    # what the table shows: the certified set with the same verdicts as the readable report and the JSON
    verdicts = parameter_verdicts(a, lr)
    shown = {v.parameter: _entry(a, v.parameter, dependent, _TABLE_STATUS[v.status]) for v in verdicts}
    added = tuple(shown[p] for p in a.check.added if p in shown and p not in a.model.structural)
    by_index: dict[int, list] = {}
    for p in sorted((v.parameter for v in verdicts if v.role == "structural"), key=lambda p: p.sort_key):
        by_index.setdefault(p.index, []).append(shown[p])
    lines = tuple(ErrorLine(j, tuple(es)) for j, es in sorted(by_index.items()))
    offset = shown[a.model.actuated_offset] if a.limb.actuated else None
    limb = a.limb
    return LimbRecord(
        names=tuple(names),
        show_names=tuple(names) != (limb.joints,),
        joints=_joints(limb),
        copies=len(names),
        n_r=limb.n_r,
        n_p=limb.n_p,
        conditions=tuple(ConditionEntry(c.i, c.k, _RELATION[c.kind]) for c in limb.conditions),
        wrenches=_wrenches(a),
        frame=a.wrenches.frame,
        offset=offset,
        structural=structural,
        removed=tuple(e for e in structural if e.removed),
        added=added,
        lines=lines,
        N=a.N,
        N_p=a.N_p,
        N_0=a.N_0,
        eq18=a.eq18,
        held=tuple(ConditionEntry(c.i, c.k, _RELATION[c.kind]) for c in limb.held),
        variety=_variety(limb),
        rank=lr.rank if lr is not None else None,
        relations=_relations(limb, lr),
        shown=tuple(shown.values()),
    )


def _groups(analyses: Sequence[LimbAnalysis], names: Sequence[str], ranks) -> list:
    """Distinct limb definitions in first-seen order (copies with the same rank result share a row)."""
    groups: dict = {}
    for i, a in enumerate(analyses):
        lr = ranks[i] if ranks is not None else None
        sig = (lr.rank, lr.minimal, lr.dependent, tuple(str(d) for d in lr.dependencies)) if lr is not None else None
        g = groups.setdefault((a.limb.key, sig), (a, lr, []))
        g[2].append(names[i])
    return list(groups.values())


def table_record(analysis, true_rank=None, title: str | None = None) -> TableRecord:
    """Build the typed record of the table (see :func:`render_table` for the arguments)."""
    if isinstance(analysis, MechanismAnalysis):
        analyses = list(analysis.limbs)
        mechanism = analysis.mechanism
        # copies share one LimbAnalysis (named after the first copy): names come from the mechanism
        names = [l.name for l in mechanism.limbs]
    elif isinstance(analysis, (LimbAnalysis, Limb)):
        return table_record([analysis], true_rank, title)
    elif isinstance(analysis, (list, tuple)) and analysis and all(isinstance(a, (LimbAnalysis, Limb)) for a in analysis):
        mechanism = None
        # a Limb names itself; a LimbAnalysis is cached per definition, so its limb
        # carries the name of the first limb analysed with that definition
        names = [a.name if isinstance(a, Limb) else a.limb.name for a in analysis]
        analyses = [analyze_limb(a) if isinstance(a, Limb) else a for a in analysis]
    else:
        raise TypeError(
            "render_table expects a MechanismAnalysis, or a LimbAnalysis / Limb or a non-empty list of them"
        )
    if title is not None and not isinstance(title, str):
        raise TypeError(f"title must be text, got {type(title).__name__}")
    ranks = None
    rank_record = None
    if true_rank is not None:
        if mechanism is None:
            raise ValueError("true_rank belongs to a mechanism: pass the MechanismAnalysis it was measured on")
        ranks = list(true_rank.limbs)
        rank_names = [r.name for r in ranks]
        if rank_names not in (names, [a.limb.name for a in analyses]):
            raise ValueError("true_rank was measured on another mechanism (limb names differ)")
    groups = _groups(analyses, names, ranks)
    limbs = tuple(_limb_record(a, names, lr) for a, lr, names in groups)
    entries = [e for l in limbs for e in l.shown]
    if true_rank is not None:
        rank_record = RankRecord(
            rank=true_rank.rank,
            referee_rank=true_rank.referee_rank,
            agree=true_rank.rank == true_rank.referee_rank,
            gap=Latex(sp.latex(sp.Float(true_rank.gap, 2))) if true_rank.gap is not None else None,
            configs=true_rank.configs,
            precision=true_rank.precision,
            sigma_min_ratio=Latex(sp.latex(sp.Float(true_rank.sigma_min_ratio, 2)))
            if getattr(true_rank, "sigma_min_ratio", None) is not None else None,
            dependent=sum(len(r.dependent) for r in ranks),
        )
    return TableRecord(
        version=Latex(symcal_version()),
        template=Latex(TEMPLATE),
        title=title,
        mechanism=mechanism.name if mechanism is not None else None,
        dof=mechanism.dof if mechanism is not None else None,
        limbs=limbs,
        sum_N=sum(a.N for a in analyses),
        non_redundant=analysis.non_redundant if mechanism is not None else None,
        eq18=analysis.eq18 if mechanism is not None else None,
        true_rank=rank_record,
        has_unidentifiable=any(e.status == "unidentifiable" for e in entries),
        has_dependent=any(e.status == "dependent" for e in entries),
        has_removed=any(l.removed for l in limbs),
        has_added=any(e.added for e in entries),
    )


#: Column widths (per cent of the text width) of the main table per layout:
#: limb, conditions, wrenches, encoder offset, structural errors.
LAYOUTS = {
    "landscape": (8, 17, 36, 7, 32),
    "portrait": (8, 14, 34, 12, 32),
}


@dataclass(frozen=True)
class Layout:
    """The page a table is made for (``name`` in :data:`LAYOUTS`) and its column widths."""

    name: str
    widths: tuple


def render_table(analysis, true_rank=None, body_only: bool = False, title: str | None = None,
                 layout: str | None = None) -> str:
    """Render the paper's Table 1 for a mechanism or for limbs.

    Parameters
    ----------
    analysis : MechanismAnalysis, or LimbAnalysis / Limb or a list of them
        From :func:`~symcal.derive.identifiability.analyze_mechanism` /
        :func:`~symcal.derive.identifiability.analyze_limb`; a :class:`~symcal.model.limbs.Limb`
        is analysed here and keeps its own name (a cached ``LimbAnalysis`` carries
        the name of the first limb analysed with its definition).  Identical limb
        definitions share one row, with their number of copies.
    true_rank : TrueRank, optional
        From :func:`symcal.rank.true_rank.true_rank` on the same mechanism: marks the
        parameters that pass Eq. (13) but are dependent, lists their regroupings
        and adds the true rank to the summary.
    body_only : bool
        Emit only the tables (for ``\\input``; the including document loads
        amsmath, array, booktabs, longtable and xcolor).  Otherwise a standalone
        pdflatex document.
    title : str, optional
        Caption text (escaped); default names the mechanism or the limbs.
    layout : {"portrait", "landscape"}, optional
        The page the table must fit: ``"portrait"`` fits the text width of a
        portrait article (default with ``body_only``), ``"landscape"`` gives the
        wrenches more room (default for the standalone document, an A4
        landscape page).  Either fits its page (checked with pdflatex by the
        tests: no overfull box).

    Returns
    -------
    str
        LaTeX source, deterministic (same input, same bytes).
    """
    if layout is None:
        layout = "portrait" if body_only else "landscape"
    if layout not in LAYOUTS:
        raise ValueError(f"layout must be one of {', '.join(LAYOUTS)}, got {layout!r}")
    record = table_record(analysis, true_rank, title)
    return latex_environment().get_template(TEMPLATE).render(
        t=record, body_only=body_only, layout=Layout(layout, LAYOUTS[layout])
    )
