"""``symcal list``: the built-in limbs and mechanisms."""

from __future__ import annotations

from symcal.cli.common import print_text
from symcal.model.catalog import CATALOG
from symcal.model.mechanisms import ALIASES, MECHANISMS


def run(args, say):
    lines = ["limbs:"]
    for k, e in CATALOG.items():
        act = f"actuated {e.actuated}" if e.actuated else "passive"
        lines.append(f"  {k:<4} {act:<11} {', '.join(e.conditions)}  [{e.source}]")
    lines.append("mechanisms:")
    for k, parts in MECHANISMS.items():
        alias = [a.lower() for a, v in ALIASES.items() if v == k]
        if isinstance(parts, dict):  # beyond the paper's family (issue 15)
            desc = " + ".join(f"{d['copies']}x{d['name']}" + (f" held {', '.join(d['held'])}" if d.get("held") else "")
                              for d in parts["limbs"])
            desc += "".join([f", motion {parts['motion']}" if parts.get("motion") else "",
                             ", overconstrained" if parts.get("overconstrained") else ""])
        else:
            desc = " + ".join(f"{c}x{n}" for n, c, _ in parts)
        lines.append(f"  {k:<9} " + desc + (f"  (alias {', '.join(alias)})" if alias else ""))
    print_text("\n".join(lines))

