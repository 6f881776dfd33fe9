"""The analysis report: a JSON-ready dict (a public interface) and its readable form.

Keys are stable once released; new information is only ever added.

>>> from symcal.model.catalog import catalog_limb
>>> rep = build_report(catalog_limb("RPS"), rank=False)
>>> rep["limbs"][0]["encoder_offset"], len(rep["limbs"][0]["structural"])
('dd2', 19)
"""

from __future__ import annotations


from dataclasses import dataclass

import sympy as sp

from symcal.errors import located
from symcal.figures import significant
from symcal.version import symcal_version
from symcal.derive.identifiability import LimbAnalysis, MechanismAnalysis, analyze_limb, analyze_mechanism
from symcal.model.limbs import Limb, show_value
from symcal.model.mechanisms import Mechanism
from symcal.model.parameters import Parameter



def _names(params) -> list[str]:
    return [p.name for p in params]


def _readable(expr) -> str:
    if sp.count_ops(expr) <= 40:
        expr = sp.trigsimp(expr)
    return str(expr)


@dataclass(frozen=True)
class Verdict:
    """The verdict on one column of the certified serial model.

    ``status`` is ``"unidentifiable"`` (Eq. 13: no virtual work on any wrench),
    ``"dependent"`` (passes Eq. 13, dependent over the motion: true rank),
    ``"identifiable"`` (in the truly minimal set), ``"not_minimal"`` (passes
    Eq. 13, left out of the truly minimal set) or ``"passes"`` (passes Eq. 13;
    no rank measured).  ``added`` marks a column the serial certificate added in
    place of a dependent §2.2 column."""

    parameter: Parameter
    role: str  # "offset" | "structural"
    status: str
    reasons: tuple
    added: bool

    @property
    def text(self) -> str:
        if self.status == "unidentifiable":
            return "unidentifiable (Eq. 13): " + "; ".join(sorted(self.reasons))
        return {
            "dependent": "passes Eq. 13 but dependent",
            "identifiable": "identifiable",
            "not_minimal": "not in the truly minimal set",
            "passes": "passes Eq. 13",
        }[self.status]


def parameter_verdicts(a: LimbAnalysis, limb_rank=None) -> tuple:
    """Verdicts on the columns symcal uses for a limb: the actuated encoder
    offset and the *certified* structural set (:attr:`SerialCheck.certified_structural`:
    the §2.2 set with dependent columns replaced).  The readable report, the JSON
    ``verdicts`` and the LaTeX table all show exactly this set.

    Parameters
    ----------
    a : LimbAnalysis
    limb_rank : LimbRank, optional
        The limb's part of :func:`symcal.rank.true_rank.true_rank`.
    """
    offset = (a.model.actuated_offset,) if a.limb.actuated else ()
    dependent = set(limb_rank.dependent) if limb_rank is not None else set()
    minimal = set(limb_rank.minimal) if limb_rank is not None else set()
    out = []
    for p in offset + tuple(a.check.certified_structural):
        if not any(a.products[p]):
            status = "unidentifiable"
        elif p.name in dependent:
            status = "dependent"
        elif limb_rank is not None:
            status = "identifiable" if p.name in minimal else "not_minimal"
        else:
            status = "passes"
        out.append(Verdict(p, "offset" if p in offset else "structural", status, _unique(a.reasons[p]),
                           p in a.check.added))
    return tuple(out)


def _unique(items) -> tuple:
    """Items in first-seen order, each once."""
    return tuple(dict.fromkeys(items))


def limb_entry(a: LimbAnalysis, name: str, limb_rank=None, limb: Limb | None = None) -> dict:
    """The report entry of one limb (Eq. 5 model, wrenches, Eq. 13 test, checks).

    ``limb`` is the limb as the mechanism defines it (its provenance and notes);
    default ``a.limb`` (an analysis is shared by equal definitions)."""
    m, c = a.model, a.check
    l = limb if limb is not None else a.limb
    verdicts = parameter_verdicts(a, limb_rank)
    entry = {
        "name": name,
        "joints": l.joints,
        "n": l.n,
        "n_r": l.n_r,
        "n_p": l.n_p,
        "actuated": l.actuated,
        "encoder_offset": m.actuated_offset.name if m.actuated_offset else None,
        "structural": _names(m.structural),
        "conditions": [str(x) for x in l.conditions],
        "nominal_fixed": {k: {"value": show_value(v), "by": l.fixed_by[k]} for k, v in l.fixed_items},
        "nominal_symbolic": list(l.free_nominal),
        "coincidences": {k: {"value": show_value(v), "by": l.fixed_by[k]} for k, v in l.fixed_items
                         if k[0] in "ad" and not k.startswith("alpha")},
        "notes": list(l.notes),
        "encoder_offsets": _names(m.encoder_offsets),
        "redundant": {p.name: why for p, why in m.redundant},
        "algorithm": m.algorithm,
        "serial_check": {
            "rank": c.rank,
            "full": c.full,
            "measured_rank": len(c.certified),
            "complete": c.complete,
            "minimal": c.minimal,
            "removed": _names(c.removed),
            "added": _names(c.added),
            "dependencies": list(c.dependencies),
            "certified_structural": _names(c.certified_structural),
        },
        "wrench_frame": f"K{a.wrenches.frame}",
        "wrenches": [
            {"kind": w.kind, "type": w.screw_type, "frame": f"K{w.frame}", "plucker": [_readable(e) for e in w.as_exprs()]}
            for w in a.wrenches.all
        ],
        "unidentifiable": _names(a.unidentifiable),
        "unidentifiable_reasons": {p.name: list(_unique(a.reasons[p])) for p in a.unidentifiable},
        "unidentifiable_certified": _names(a.unidentifiable_certified),
        "verdicts": {v.parameter.name: {"role": v.role, "status": v.status, "verdict": v.text, "added": v.added}
                     for v in verdicts},
        "encoder_offset_visible": a.offset_visible,
        "N": a.N,
        "N_p": a.N_p,
        "N_0": a.N_0,
        "eq18": a.eq18,
    }
    if l.has_variety:  # added keys (issue 15): the exact tests ran on a variety of the joint values
        from symcal.derive.variety import limb_variety

        entry["held"] = [str(x) for x in l.held]
        entry["motion"] = l.motion
        entry["variety"] = [r.to_json() for r in limb_variety(l).relations]
    if limb_rank is not None:
        entry["rank"] = limb_rank.rank
        entry["referee_rank"] = limb_rank.referee_rank
        entry["exact_rank"] = limb_rank.exact_rank
        entry["minimal"] = list(limb_rank.minimal)
        entry["dependent"] = list(limb_rank.dependent)
        entry["dependencies"] = [
            {"parameter": d.parameter, "combination": d.combination, "decided": d.decided, "how": d.how}
            for d in limb_rank.dependencies
        ]
    return entry


def analyze_located(target: Mechanism | Limb, algorithm: str = "forward"):
    """:func:`analyze_limb` / :func:`analyze_mechanism` with every error naming
    where the failing limb was defined (spec file and key, e.g.
    ``robot.toml: limbs[2]: ...``)."""
    if isinstance(target, Limb):
        with located(target.origin):
            return analyze_limb(target, algorithm)
    for limb in target.distinct_limbs():
        with located(limb.origin):
            analyze_limb(limb, algorithm)
    return analyze_mechanism(target, algorithm)


def _with_figures(check: dict) -> dict:
    """A copy of a check's dict (motion, overconstrained) with its gaps to
    :data:`~symcal.figures.FIGURE_DIGITS` significant digits."""
    out = dict(check)
    if "gap" in out:
        out["gap"] = significant(out["gap"])
    if isinstance(out.get("in_plane"), dict):
        out["in_plane"] = _with_figures(out["in_plane"])
    return out


def build_report(target: Mechanism | Limb, rank: bool = True, seed: int = 0, configs: int | None = None,
                 precision: str = "double", algorithm: str = "forward", progress=None, timing: bool = False,
                 grow: bool = True) -> dict:
    """Analyse a mechanism or a lone limb and return the JSON-ready report.

    For a mechanism with ``rank=True`` the true rank is measured on the numeric
    instance (:func:`symcal.rank.true_rank.true_rank`, with ``configs`` and ``grow``: by
    default the number of configurations is raised until the rank stops growing):
    the machine's given geometry when the mechanism has one
    (``rank_check.geometry == "given"``), else the random instance picked by
    ``seed``; for a lone limb the rank is the measured rank of its certified
    serial model.  ``timing=True`` adds the wall time of the rank check
    (``rank_check.seconds``); it is off by default so that the report is
    byte-identical across runs.
    """
    say = progress or (lambda msg: None)
    rep = {"symcal_version": symcal_version()}
    if isinstance(target, Limb):
        return _limb_report(rep, target, algorithm, say)
    say(f"deriving {len(target.distinct_limbs())} distinct limb(s) of {target.name}")
    ma: MechanismAnalysis = analyze_located(target, algorithm)
    tr = None
    if rank:
        from symcal.rank.true_rank import true_rank

        with located(f"{target.origin}: limbs" if target.origin else ""):
            tr = true_rank(target, seed=seed, configs=configs, precision=precision, analysis=ma, progress=say,
                           grow=grow)
    rep.update(
        name=target.name,
        kind="mechanism",
        dof=target.dof,
        limbs=[limb_entry(a, l.name, tr.limbs[i] if tr else None, limb=l)
               for i, (a, l) in enumerate(zip(ma.limbs, target.limbs))],
        counts={"non_redundant": ma.non_redundant, "eq18": ma.eq18},
    )
    if target.motion:
        rep["motion"] = {"claimed": target.motion}
    if target.overconstrained:  # Eq. (18) assumes the G-K count; with redundant constraints it is not defined
        rep["counts"]["eq18_defined"] = False
        rep["overconstrained"] = {"model": "least-squares closure (Moore-Penrose solution of the stacked Eq. 8)"}
    if tr is not None:
        _add_true_rank(rep, tr, seed, timing)
    return rep


def _limb_report(rep: dict, limb: Limb, algorithm: str, say) -> dict:
    """:func:`build_report` of a lone limb: ``rep`` completed with its entry and counts."""
    say(f"deriving limb {limb.name}")
    a = analyze_located(limb, algorithm)
    entry = limb_entry(a, limb.name, limb=limb)
    measured = len(a.check.certified)
    rep.update(
        name=limb.name,
        kind="limb",
        dof=None,
        limbs=[entry],
        counts={
            "non_redundant": (1 if limb.actuated else 0) + a.N,
            "eq18": a.eq18,
            "serial": measured,
            "rank": measured,
            "serial_upper_bound": a.check.full,
        },
    )
    return rep


def _add_true_rank(rep: dict, tr, seed: int, timing: bool) -> None:
    """Add the true rank ``tr`` to a mechanism's report: the count, ``rank_check``, the
    instance's motion, held-condition and overconstraint checks, and the instance."""
    from symcal.rank.true_rank import gap_text

    rep["counts"]["rank"] = tr.rank
    rep["rank_check"] = {
        "referee_rank": tr.referee_rank,
        "agree": tr.agree,
        "gap": significant(tr.gap),
        "referee_gap": significant(tr.referee_gap),
        "gap_mp": significant(tr.gap_mp),
        "threshold": tr.threshold,
        "configurations": tr.configs,
        "precision": tr.precision,
        "seed": seed,
        "geometry": tr.instance.geometry,
        "configurations_compared": tr.configs_compared,
        "configurations_requested": tr.configs_requested,
        "automatic": tr.automatic,
        "rows": tr.rows,
        "columns": tr.columns,
        "full_column_rank": tr.full_column_rank,
        "sigma_min_ratio": significant(tr.sigma_min_ratio),
        "evidence": gap_text(tr.gap) if not tr.full_column_rank else
        f"full column rank: all {tr.columns} columns independent, sigma_min/sigma_max = {tr.sigma_min_ratio:.1e}",
    }
    if tr.motion_check is not None:
        rep["motion"].update(checked=_with_figures(tr.motion_check))
    if tr.held_check is not None:
        rep["held_check"] = tr.held_check
    if tr.constraints is not None:
        rep["overconstrained"].update(_with_figures(tr.constraints))
    if timing:
        rep["rank_check"]["seconds"] = round(tr.seconds, 3)
    rep["instance"] = tr.instance.to_json()["instance"]


# ---------------------------------------------------------------------------------------
# readable form
# ---------------------------------------------------------------------------------------

def _table(rows: list[list[str]], header: list[str]) -> str:
    widths = [max(len(str(r[i])) for r in rows + [header]) for i in range(len(header))]
    fmt = "  ".join("{:<%d}" % w for w in widths)
    out = [fmt.format(*header), fmt.format(*["-" * w for w in widths])]
    out += [fmt.format(*[str(c) for c in r]) for r in rows]
    return "\n".join(line.rstrip() for line in out)


def format_report(rep: dict) -> str:
    """A report a person can scan: per limb the model and the verdicts on the
    certified set, then Eq. 9, Eq. 18 and the true rank side by side."""
    lines = [f"symcal {rep['symcal_version']} -- {rep['kind']} {rep['name']}" + (f" (DOF {rep['dof']})" if rep["dof"] else "")]
    shown = {}
    for e in rep["limbs"]:
        lines += _limb_lines(e, shown)
    c = rep["counts"]
    lines.append("")
    eq18 = c["eq18"] if c.get("eq18_defined", True) else f"({c['eq18']}: not defined, overconstrained)"
    rows = [["Eq. (9)  non-redundant", c["non_redundant"]], ["Eq. (18) paper's identifiable (§2.2 set)", eq18]]
    if "rank" in c:
        label = "rank of the certified serial model (measured)" if rep["kind"] == "limb" else "true rank over the motion"
        rows.append([label, c["rank"]])
    lines.append(_table(rows, ["count", "value"]))
    if "rank_check" in rep:
        lines += _rank_check_lines(rep)
    lines += _check_lines(rep)
    return "\n".join(lines)


def _limb_lines(e: dict, shown: dict) -> list:
    """The lines of limb entry ``e``; a definition already in ``shown`` (key -> limb name) is
    named, not repeated."""
    lines = []
    key = (e["joints"], tuple(e["conditions"]), e["actuated"], tuple(e["structural"]),
           tuple(sorted((k, v["value"]) for k, v in e["nominal_fixed"].items())))
    if key in shown:
        return [f"\n{e['name']}: same definition as {shown[key]}" + (f"; rank {e['rank']}" if "rank" in e else "")]
    shown[key] = e["name"]
    act = f"actuated joint {e['actuated']}, encoder offset {e['encoder_offset']}" if e["actuated"] else "passive"
    lines.append(f"\n{e['name']}: {e['joints']}  n={e['n']} (n_r={e['n_r']}, n_p={e['n_p']}), {act}")
    lines.append(f"  conditions: {', '.join(e['conditions']) or 'none'}")
    lines.append(f"  COINCIDENCES (fixed nominal lengths): {_by_source(e.get('coincidences', {})) or 'none'}")
    angles = {k: v for k, v in e["nominal_fixed"].items() if k not in e.get("coincidences", {})}
    lines.append(f"  fixed angles: {_by_source(angles) or 'none'}")
    for note in e.get("notes", []):
        lines.append(f"  NOTE: {note}")
    if e.get("variety"):
        lines.append(f"  held by the mechanism: {', '.join(e['held']) or 'none'}"
                     + (f"; motion {e['motion']}" if e.get("motion") else ""))
        lines.append("  exact tests on the variety: " + "; ".join(
            f"{r['relation']} ({r['why']})" for r in e["variety"]))
    for w in e["wrenches"]:
        lines.append(f"  {w['kind']:<10} {w['type']:<6} in {w['frame']}: ({', '.join(w['plucker'][:3])}; {', '.join(w['plucker'][3:])})")
    rows = [[p, v["role"] + (" (added)" if v["added"] else ""), v["verdict"]] for p, v in e["verdicts"].items()]
    lines.append(_table(rows, ["parameter", "role", "verdict"]).replace("\n", "\n  ").join(["  ", ""]))
    sc = e["serial_check"]
    if not sc["minimal"]:
        lines.append(f"  serial check: the §2.2 set has rank {sc['rank']} (upper bound {sc['full']}): " + "; ".join(sc["dependencies"]))
        lines.append(f"  certified serial model ({sc['measured_rank']} columns, measured): removed "
                     f"{', '.join(sc['removed']) or 'none'}, added {', '.join(sc['added']) or 'none'}")
    for d in e.get("dependencies", []):
        rhs = " + ".join(f"({c})*{k}" for k, c in d["combination"].items()) or "0"
        lines.append(f"  dependency [{d['decided']}]: {d['parameter']} = {rhs}")
    return lines


def _rank_check_lines(rep: dict) -> list:
    """The rank check of a mechanism: both paths' ranks and their evidence, per-limb ranks,
    overconstraint."""
    c = rep["counts"]
    lines = []
    rc = rep["rank_check"]
    verdict = "agree" if rc["agree"] else "DISAGREE"
    if rc.get("full_column_rank"):
        evidence = f"full column rank (all {rc['columns']} columns independent, sigma_min/sigma_max {rc['sigma_min_ratio']:.1e})"
    else:
        evidence = f"singular-value gap {rc['gap']:.1e}"
    gap = f", mp gap {rc['gap_mp']:.1e}" if rc.get("gap_mp") else ""
    how = "chosen automatically" if rc.get("automatic", False) else "as requested"
    lines.append(
        f"rank check: symcal model {c['rank']} vs complete referee {rc['referee_rank']} ({verdict}); "
        f"{evidence}{gap}; {rc['configurations']} configurations, {how} (the same rank with "
        f"{rc['configurations_compared']}), seed {rc['seed']}"
        + ("; on the given geometry" if rc.get("geometry") == "given" else "")
        + (f", {rc['seconds']} s" if "seconds" in rc else "")
    )
    per = ", ".join(f"{e['name']} {e['rank']}" for e in rep["limbs"])
    lines.append(f"per-limb rank: {per}")
    if "overconstrained" in rep and "rank" in rep["overconstrained"]:
        o = rep["overconstrained"]
        lines.append(
            f"overconstrained: {o['constraint_wrenches']} constraint wrenches of rank {o['rank']}: {o['redundant']} "
            f"redundant (Dai-Huang-Lipkin), mobility {o['mobility']}, G-K count {o['gk']}; model: {o['model']}; "
            f"per-limb ranks are the ranks of each limb's columns (they need not add up)"
        )
    return lines


def _check_lines(rep: dict) -> list:
    """The held conditions and the claimed motion as checked on the instance."""
    lines = []
    if "held_check" in rep:
        h = rep["held_check"]
        lines.append(f"held conditions checked on the instance: deviation {h['deviation']:.1e} over "
                     f"{h['configurations']} configurations (tolerance {h['tolerance']:g})")
    if "motion" in rep and "checked" in rep["motion"]:
        m = rep["motion"]["checked"]
        lines.append(f"motion '{m['motion']}' checked on the instance: deviation {m['deviation']:.1e} over "
                     f"{m['configurations']} configurations (tolerance {m['tolerance']:g})")
        if "in_plane" in m:
            ip = m["in_plane"]
            lines.append(
                f"in the plane (3-component twists): rank {ip['rank']} (symcal model) vs {ip['referee_rank']} (referee)"
                + (f", gap {ip['gap']:.1e}" if ip["gap"] else ", full column rank")
                + ("" if ip["saturated"] else "; NOT saturated: the rank still grows with the configurations")
            )
    return lines


def _by_source(fixed: dict) -> str:
    """``a1=0, a2=0 (catalog RPS coincidence); a3=0 (S joint 3-5: axes concurrent)``: values grouped by what fixed them."""
    groups: dict = {}
    for k, v in fixed.items():
        groups.setdefault(v["by"], []).append(f"{k}={v['value']}")
    return "; ".join(f"{', '.join(vals)} ({by})" for by, vals in groups.items())
