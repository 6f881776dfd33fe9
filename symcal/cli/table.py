"""``symcal table TARGET... -o FILE``: the LaTeX table of the paper's Table 1 for one mechanism, one
or more limbs, or one serial robot."""

from __future__ import annotations

import os

from symcal.cli.common import check_output, load_target, write
from symcal.errors import SymcalError


def run(args, say):
    from symcal.targets import kind

    out = check_output(args.output, args.targets)
    suffix = os.path.splitext(str(args.output))[1].lower()
    if suffix in (".pdf", ".dvi", ".ps", ".png", ".svg"):  # the text would land in a file that names a format it is not
        raise SymcalError(f"table writes LaTeX source, not {suffix[1:].upper()}: name the output .tex "
                          "(then pdflatex it; --body-only gives a fragment for \\input)")
    machines = [load_target(args, t) for t in args.targets]
    kinds = [kind(m) for m in machines]
    # a serial robot's table, one mechanism's, or the limbs' (refused unless every target is a limb)
    table = "serial" if "serial" in kinds else "mechanism" if kinds == ["mechanism"] else "limb"
    BY_KIND[table](args, machines, kinds, out, say)


def _serial_table(args, machines, kinds, out, say):
    from symcal.emit.serial_table import render_serial_table
    from symcal.serial.analysis import analyze_robot

    if len(machines) != 1:
        raise SymcalError("give one serial robot (a URDF with --tip, or a serial TOML spec) per table")
    if args.no_rank or args.layout is not None:
        raise SymcalError("--no-rank and --layout are for mechanisms and limbs; a serial robot's table always has "
                          "its counts")
    rep = analyze_robot(machines[0], seed=args.seed, position_only=True, progress=say)
    write(out, render_serial_table(rep, body_only=args.body_only), args.output)


def _no_chain_options(args):
    if args.tip is not None or args.base is not None:
        raise SymcalError("--tip and --base are for URDF files (*.urdf)")


def _mechanism_table(args, machines, kinds, out, say):
    from symcal.emit.latex import render_table
    from symcal.errors import located
    from symcal.rank.report import analyze_located

    _no_chain_options(args)
    mech = machines[0]
    say(f"deriving {mech.name}")
    ma = analyze_located(mech)
    tr = None
    if not args.no_rank:
        from symcal.rank.true_rank import true_rank

        with located(f"{mech.origin}: limbs" if mech.origin else ""):
            tr = true_rank(mech, seed=args.seed, analysis=ma, progress=say)
    write(out, render_table(ma, tr, body_only=args.body_only, layout=args.layout), args.output)


def _limb_table(args, machines, kinds, out, say):
    from symcal.emit.latex import render_table
    from symcal.rank.report import analyze_located

    _no_chain_options(args)
    if not all(k == "limb" for k in kinds):
        raise SymcalError("give one mechanism, or one or more limbs")
    text = render_table([analyze_located(t) for t in machines], None, body_only=args.body_only, layout=args.layout)
    write(out, text, args.output)


#: The table of each kind of target (:func:`symcal.targets.kind`): "limb" also takes what is refused.
BY_KIND = {"serial": _serial_table, "mechanism": _mechanism_table, "limb": _limb_table}
