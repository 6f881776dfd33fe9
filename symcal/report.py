"""The analysis report: a JSON-ready dict (a public interface) and its readable form.

Keys are stable once released; new information is only ever added.

>>> from symcal.limbs import catalog_limb
>>> rep = build_report(catalog_limb("RPS"), rank=False)
>>> rep["limbs"][0]["encoder_offset"], len(rep["limbs"][0]["structural"])
('dd2', 19)
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

import sympy as sp

from .identifiability import LimbAnalysis, MechanismAnalysis, analyze_limb, analyze_mechanism
from .limbs import Limb, show_value
from .mechanisms import Mechanism


def symcal_version() -> str:
    try:
        return version("symcal")
    except PackageNotFoundError:  # running from a source tree
        return "0.1.0"


def _names(params) -> list[str]:
    return [p.name for p in params]


def _readable(expr) -> str:
    if sp.count_ops(expr) <= 40:
        expr = sp.trigsimp(expr)
    return str(expr)


def limb_entry(a: LimbAnalysis, name: str, limb_rank=None) -> dict:
    """The report entry of one limb (Eq. 5 model, wrenches, Eq. 13 test, checks)."""
    l, m, c = a.limb, a.model, a.check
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
        "encoder_offsets": _names(m.encoder_offsets),
        "redundant": {p.name: why for p, why in m.redundant},
        "algorithm": m.algorithm,
        "serial_check": {
            "rank": c.rank,
            "full": c.full,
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
        "unidentifiable_reasons": {p.name: list(a.reasons[p]) for p in a.unidentifiable},
        "encoder_offset_visible": a.offset_visible,
        "N": a.N,
        "N_p": a.N_p,
        "N_0": a.N_0,
        "eq18": a.eq18,
    }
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


def build_report(target: Mechanism | Limb, rank: bool = True, seed: int = 0, configs: int = 20,
                 precision: str = "double", algorithm: str = "forward", progress=None, timing: bool = False) -> dict:
    """Analyse a mechanism or a lone limb and return the JSON-ready report.

    For a mechanism with ``rank=True`` the true rank is measured on the numeric
    instance (:func:`symcal.rank.true_rank`): the machine's given geometry when the
    mechanism has one (``rank_check.geometry == "given"``), else the random instance
    picked by ``seed``; for a lone limb
    the rank is the certified serial rank of its chain.  ``timing=True`` adds the
    wall time of the rank check (``rank_check.seconds``); it is off by default so
    that the report is byte-identical across runs.
    """
    say = progress or (lambda msg: None)
    rep = {"symcal_version": symcal_version()}
    if isinstance(target, Limb):
        say(f"deriving limb {target.name}")
        a = analyze_limb(target, algorithm)
        entry = limb_entry(a, target.name)
        rep.update(
            name=target.name,
            kind="limb",
            dof=None,
            limbs=[entry],
            counts={
                "non_redundant": (1 if target.actuated else 0) + a.N,
                "eq18": a.eq18,
                "serial": a.check.full,
                "rank": a.check.full,
            },
        )
        return rep
    say(f"deriving {len(target.distinct_limbs())} distinct limb(s) of {target.name}")
    ma: MechanismAnalysis = analyze_mechanism(target, algorithm)
    tr = None
    if rank:
        from .rank import true_rank

        tr = true_rank(target, seed=seed, configs=configs, precision=precision, analysis=ma, progress=say)
    rep.update(
        name=target.name,
        kind="mechanism",
        dof=target.dof,
        limbs=[limb_entry(a, l.name, tr.limbs[i] if tr else None) for i, (a, l) in enumerate(zip(ma.limbs, target.limbs))],
        counts={"non_redundant": ma.non_redundant, "eq18": ma.eq18},
    )
    if tr is not None:
        rep["counts"]["rank"] = tr.rank
        rep["rank_check"] = {
            "referee_rank": tr.referee_rank,
            "agree": tr.agree,
            "gap": tr.gap,
            "referee_gap": tr.referee_gap,
            "gap_mp": tr.gap_mp,
            "threshold": tr.threshold,
            "configurations": tr.configs,
            "precision": tr.precision,
            "seed": seed,
            "geometry": tr.instance.geometry,
        }
        if timing:
            rep["rank_check"]["seconds"] = round(tr.seconds, 3)
        rep["instance"] = tr.instance.to_json()["instance"]
    return rep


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
    """A report a person can scan: per limb the model and the Eq. 13 verdicts,
    then Eq. 9, Eq. 18 and the true rank side by side."""
    lines = [f"symcal {rep['symcal_version']} -- {rep['kind']} {rep['name']}" + (f" (DOF {rep['dof']})" if rep["dof"] else "")]
    shown = {}
    for e in rep["limbs"]:
        key = (e["joints"], tuple(e["conditions"]), e["actuated"], tuple(e["structural"]))
        if key in shown:
            lines.append(f"\n{e['name']}: same definition as {shown[key]}" + (f"; rank {e['rank']}" if "rank" in e else ""))
            continue
        shown[key] = e["name"]
        act = f"actuated joint {e['actuated']}, encoder offset {e['encoder_offset']}" if e["actuated"] else "passive"
        lines.append(f"\n{e['name']}: {e['joints']}  n={e['n']} (n_r={e['n_r']}, n_p={e['n_p']}), {act}")
        lines.append(f"  conditions: {', '.join(e['conditions']) or 'none'}")
        fixed = ", ".join(f"{k}={v['value']}" for k, v in e["nominal_fixed"].items())
        lines.append(f"  fixed nominal: {fixed or 'none'}")
        for w in e["wrenches"]:
            lines.append(f"  {w['kind']:<10} {w['type']:<6} in {w['frame']}: ({', '.join(w['plucker'][:3])}; {', '.join(w['plucker'][3:])})")
        rows = []
        unid = set(e["unidentifiable"])
        dep = set(e.get("dependent", []))
        minimal = set(e.get("minimal", []))
        for p in ([e["encoder_offset"]] if e["encoder_offset"] else []) + e["structural"]:
            if p in unid:
                verdict = "unidentifiable (Eq. 13): " + "; ".join(sorted(set(e["unidentifiable_reasons"][p])))
            elif p in dep:
                verdict = "passes Eq. 13 but dependent"
            elif "minimal" in e:
                verdict = "identifiable" if p in minimal else "not in the truly minimal set"
            else:
                verdict = "passes Eq. 13"
            rows.append([p, "offset" if p == e["encoder_offset"] else "structural", verdict])
        lines.append(_table(rows, ["parameter", "role", "verdict"]).replace("\n", "\n  ").join(["  ", ""]))
        sc = e["serial_check"]
        if not sc["minimal"]:
            lines.append(f"  serial check: the §2.2 set has rank {sc['rank']} of {sc['full']}: " + "; ".join(sc["dependencies"]))
            lines.append(f"  certified serial model: removed {', '.join(sc['removed'])}, added {', '.join(sc['added'])}")
        extra = [x for x in e.get("minimal", []) if x not in e["structural"] and x != e["encoder_offset"]]
        if extra:
            lines.append(f"  truly minimal set also keeps: {', '.join(extra)}")
        for d in e.get("dependencies", []):
            rhs = " + ".join(f"({c})*{k}" for k, c in d["combination"].items()) or "0"
            lines.append(f"  dependency [{d['decided']}]: {d['parameter']} = {rhs}")
    c = rep["counts"]
    lines.append("")
    rows = [["Eq. (9)  non-redundant", c["non_redundant"]], ["Eq. (18) paper's identifiable", c["eq18"]]]
    if "rank" in c:
        label = "true rank (certified serial)" if rep["kind"] == "limb" else "true rank over the motion"
        rows.append([label, c["rank"]])
    lines.append(_table(rows, ["count", "value"]))
    if "rank_check" in rep:
        rc = rep["rank_check"]
        verdict = "agree" if rc["agree"] else "DISAGREE"
        gap = f", mp gap {rc['gap_mp']:.1e}" if rc.get("gap_mp") else ""
        lines.append(
            f"rank check: symcal model {c['rank']} vs complete referee {rc['referee_rank']} ({verdict}); "
            f"singular-value gap {rc['gap']:.1e}{gap}; {rc['configurations']} configurations, seed {rc['seed']}"
            + ("; on the given geometry" if rc.get("geometry") == "given" else "")
            + (f", {rc['seconds']} s" if "seconds" in rc else "")
        )
        per = ", ".join(f"{e['name']} {e['rank']}" for e in rep["limbs"])
        lines.append(f"per-limb rank: {per}")
    return "\n".join(lines)
