"""Given machine geometry: load each example spec, fit it, and measure its true rank.

For every ``examples/*.toml`` prints the fit time (spec load: parse, compact-form
expansion, MDH+β fit and validation), the closure residual at home, the counts
(Eq. 9, Eq. 18, the true rank and the referee's rank) and the rank-check time;
then the same counts on a random instance of the same limb definitions, to show
whether the machine's geometry is generic.

    PYTHONPATH=. python3 benchmarks/bench_given_geometry.py
"""

from __future__ import annotations

import time
from pathlib import Path

from symcal.errors import GeometryError
from symcal.numeric.build import build_instance
from symcal.derive.identifiability import analyze_mechanism
from symcal.numeric.kinematics import closure_residual
from symcal.model.mechanisms import Mechanism
from symcal.rank.true_rank import true_rank
from symcal.targets import load_spec

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def main():
    print(f"{'spec':<24} {'form':<6} {'load s':>7} {'closure':>9} {'Eq9':>4} {'Eq18':>5} {'rank':>5} {'ref':>4} "
          f"{'rank s':>7} {'random rank':>11}")
    for path in sorted(EXAMPLES.glob("*.toml")):
        t0 = time.perf_counter()
        m = load_spec(path)
        t_load = time.perf_counter() - t0
        if not isinstance(m, Mechanism):  # a serial robot (ur5_serial.toml): benchmarks/bench_serial_robots.py
            continue
        if m.geometry is None:  # a random instance (tsai_3upu.toml, ...): benchmarks/bench_beyond.py
            continue
        inst = build_instance(m)
        res = closure_residual(inst, inst.home)
        ma = analyze_mechanism(m)
        t0 = time.perf_counter()
        tr = true_rank(m, analysis=ma)
        t_rank = time.perf_counter() - t0
        try:  # same limbs, no geometry
            rnd = true_rank(Mechanism.define(m.name, m.limbs, motion=m.motion, overconstrained=m.overconstrained),
                            analysis=ma)
            assert rnd.instance.geometry == "random"
            random_rank = f"{rnd.rank:5d}/{rnd.referee_rank:<5d}"
        except GeometryError:  # e.g. the Exechon: a random draw of its limbs is not overconstrained the same way
            random_rank = "  n/a (random limbs lose the machine's redundancy)"
        print(f"{path.name:<24} {m.geometry.form:<6} {t_load:7.3f} {res:9.1e} {ma.non_redundant:4d} {ma.eq18:5d} "
              f"{tr.rank:5d} {tr.referee_rank:4d} {t_rank:7.2f} {random_rank}")


if __name__ == "__main__":
    main()
