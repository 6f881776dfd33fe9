"""Audit symcal's exact decisions numerically, in 50-digit arithmetic.

For catalog limbs, fully generic limbs (every nominal dimension symbolic, up to
6 one-DOF joints: RRRRR, RRRRRR, generic UPS/RPS, PRRRRR, RPRPRR ...) and random
valid limbs (<= 5 one-DOF joints), every exact decision is re-checked at random configurations and dimensions with mpmath
(mp.dps = 50), evaluating each ring element with ``TrigRing.evaluate``:

* reciprocal products wrench . error twist (identifiability.products): a claimed
  zero must be < 1e-40 at every sampled point, a claimed non-zero must exceed
  1e-30 at some sampled point;
* the wrench system itself: constraint wrenches do no work on any joint twist,
  the actuation wrench none on the passive joint twists;
* the limb's conditions: w_i . w_k = 0 (perp) or 1 (parallel) at every point;
* exact dependency vectors of rank.limb_dependencies: every wrench .
  sum_j c_j xi_j < 1e-40 at every point.

    PYTHONPATH=. python3 tools/audit_exactness.py --random 60
"""

from __future__ import annotations

import argparse
import collections
import multiprocessing as mp
import os
import random
import signal
import sys
import time
import traceback

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

ZERO_TOL = 1e-40
NONZERO_TOL = 1e-30

# fully generic limbs: no conditions, no nominal values (U/S imply their own)
GENERIC = [("RRRRR", None), ("RRRRRR", 1), ("PRRRRR", 1), ("RPRPRR", 2), ("RRPRRR", 3), ("RRRRRP", 6),
           ("UPS", 3), ("RPS", 2), ("PUS", 1), ("UPU", 3), ("SPR", 4), ("UPR", 3), ("PRS", 1), ("RRRPR", 4),
           ("RRPPRR", 1)]


class Timeout(Exception):
    pass


def _alarm(signum, frame):
    raise Timeout()


def random_limb_spec(rng: random.Random):
    """A random joint string with at most 5 one-DOF joints and random conditions."""
    sizes = {"R": 1, "P": 1, "U": 2, "S": 3}
    while True:
        joints = "".join(rng.choice("RRPPUS") for _ in range(rng.randint(1, 4)))
        n = sum(sizes[c] for c in joints)
        if n <= 5:
            break
    conds = []
    for _ in range(rng.randint(0, 4)):
        i = rng.randint(0, n)
        k = i + 1 if rng.random() < 0.75 else rng.randint(i + 2, n + 1) if i + 2 <= n + 1 else i + 1
        conds.append(f"w{i} {rng.choice(['perp', '='])} w{k}")
    nominal = {}
    for _ in range(rng.randint(0, 2)):
        j = rng.randint(1, n)
        nominal[f"{rng.choice(['a', 'd'])}{j}"] = rng.choice([0, 1, 2])
    actuated = rng.randint(1, n) if rng.random() < 0.8 else None
    return joints, actuated, conds, nominal


def _point(R, rng, mpmath):
    vals = {}
    for x in R.angles:
        vals[x] = mpmath.mpf(rng.uniform(-3.1, 3.1)) + mpmath.mpf(rng.random()) * mpmath.mpf(10) ** -20
    for x in R.lengths:
        vals[x] = mpmath.mpf(rng.uniform(-2.0, 2.0)) + mpmath.mpf(rng.random()) * mpmath.mpf(10) ** -20
    return vals


def evaluate(R, p, values, mpmath):
    """``R.evaluate(p, values)`` in the current mpmath precision."""
    return R.evaluate(p, values)


def audit_limb(args):
    """Returns (label, status, counts dict, disagreements list)."""
    label, spec, points, box, seed = args
    import mpmath

    mpmath.mp.dps = 50
    from symcal.errors import GeometryError, SpecError
    from symcal.derive.frames import local_frames
    from symcal.derive.identifiability import analyze_limb
    from symcal.model.limbs import Limb
    from symcal.model.catalog import catalog_limb
    from symcal.rank.dependencies import limb_dependencies

    counts = collections.Counter()
    bad = []
    try:
        limb = catalog_limb(spec) if isinstance(spec, str) else Limb.define(*spec)
    except SpecError:
        return label, "rejected", counts, bad
    signal.setitimer(signal.ITIMER_REAL, box)
    try:
        a = analyze_limb(limb)
        cols, basis, _rank = limb_dependencies(limb)
    except Timeout:
        return label, "time-out", counts, bad
    except GeometryError:
        signal.setitimer(signal.ITIMER_REAL, 0)
        return label, "geometry", counts, bad
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)

    L = local_frames(limb)
    R = L.ring
    rng = random.Random(seed)
    pts = [_point(R, rng, mpmath) for _ in range(points)]
    ev = lambda e, v: evaluate(R, e, v, mpmath)  # noqa: E731
    vec = lambda xs, v: [ev(e, v) for e in xs]  # noqa: E731
    dot = lambda u, w: mpmath.fsum(x * y for x, y in zip(u, w))  # noqa: E731

    ws = a.wrenches.all
    W = [[vec(w.vector, v) for w in ws] for v in pts]  # W[point][wrench]

    # 1. reciprocal products
    for p, flags in a.products.items():
        tw = L.error_twist(p)
        T = [vec(tw, v) for v in pts]
        for k, nonzero in enumerate(flags):
            vals = [abs(dot(W[i][k], T[i])) for i in range(len(pts))]
            if nonzero:
                counts["non-zero products"] += 1
                if max(vals) <= NONZERO_TOL:
                    bad.append(f"{label}: product W{k} . {p.name} claimed non-zero, max |value| {mpmath.nstr(max(vals), 5)}")
            else:
                counts["zero products"] += 1
                if max(vals) >= ZERO_TOL:
                    bad.append(f"{label}: product W{k} . {p.name} claimed zero, |value| {mpmath.nstr(max(vals), 5)}")

    # 2. the wrench system: reciprocity with the joint twists
    JT = {j: [vec(L.joint_twist(j), v) for v in pts] for j in range(1, limb.n + 1)}
    for k, w in enumerate(ws):
        joints = limb.passive if w.kind == "actuation" else range(1, limb.n + 1)
        for j in joints:
            counts["wrench reciprocity"] += 1
            m = max(abs(dot(W[i][k], JT[j][i])) for i in range(len(pts)))
            if m >= ZERO_TOL:
                bad.append(f"{label}: {w.kind} wrench W{k} does work {mpmath.nstr(m, 5)} on joint {j}")
        if w.kind == "actuation":
            counts["actuation visible"] += 1
            m = max(abs(dot(W[i][k], JT[limb.actuated][i])) for i in range(len(pts)))
            if m <= NONZERO_TOL:
                bad.append(f"{label}: actuation wrench does no work on the actuated joint {limb.actuated}")

    # 3. conditions
    for c in limb.conditions:
        counts["conditions"] += 1
        ui, uk = L.axis(c.i, "w"), L.axis(c.k, "w")
        for v in pts:
            d = dot(vec(ui, v), vec(uk, v))
            target = 0 if c.kind == "perp" else 1
            if abs(d - target) >= ZERO_TOL:
                bad.append(f"{label}: condition {c.ascii} fails, w{c.i}.w{c.k} = {mpmath.nstr(d, 8)}")
                break

    # 4. exact dependency vectors
    if basis:
        XI = {ci: [vec(L.error_twist(p), v) for v in pts] for ci, p in enumerate(cols)}
        for b_i, b in enumerate(basis):
            counts["dependency vectors"] += 1
            for i, v in enumerate(pts):
                cvals = [ev(c, v) for c in b]
                # a null vector is defined up to scale: normalise it (max |c_j| = 1) at this
                # point, then require the strict absolute bound
                big = max(abs(x) for x in cvals)
                if big == 0:
                    continue
                cvals = [x / big for x in cvals]
                comb = [mpmath.fsum(cvals[ci] * XI[ci][i][r] for ci in range(len(cols))) for r in range(6)]
                m = max(abs(dot(W[i][k], comb)) for k in range(len(ws)))
                counts["dependency checks"] += 1
                if m >= ZERO_TOL:
                    bad.append(f"{label}: dependency vector {b_i} does work {mpmath.nstr(m, 5)}")
                    break
            if all(all(abs(ev(c, v)) < ZERO_TOL for c in b) for v in pts[:1]):
                bad.append(f"{label}: dependency vector {b_i} is zero at a random point")
    return label, "audited", counts, bad


def _init():
    signal.signal(signal.SIGALRM, _alarm)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--random", type=int, default=60, help="random limbs to draw (rejected definitions are skipped)")
    ap.add_argument("--points", type=int, default=4)
    ap.add_argument("--box", type=float, default=20.0, help="time box per limb derivation, seconds")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-generic", action="store_true", help="skip the fully generic limbs")
    args = ap.parse_args(argv)

    from symcal.model.catalog import CATALOG

    rng = random.Random(args.seed)
    jobs = [(f"catalog {k}", k, args.points, args.box, args.seed * 1000 + i) for i, k in enumerate(CATALOG)]
    if not args.no_generic:
        jobs += [(f"generic {j} a{a}", (j, a, [], {}), args.points, args.box, args.seed * 1000 + 50 + i)
                 for i, (j, a) in enumerate(GENERIC)]
    for i in range(args.random):
        spec = random_limb_spec(rng)
        jobs.append((f"random#{i} {spec!r}", spec, args.points, args.box, args.seed * 1000 + 100 + i))
    t0 = time.perf_counter()
    status = collections.Counter()
    total = collections.Counter()
    bad = []
    with mp.get_context("fork").Pool(args.workers, initializer=_init, maxtasksperchild=20) as pool:
        for label, st, counts, b in pool.imap_unordered(audit_limb, jobs):
            status[st] += 1
            total.update(counts)
            bad += b
    dt = time.perf_counter() - t0
    ngen = 0 if args.no_generic else len(GENERIC)
    print(f"audit_exactness: {len(jobs)} limbs ({len(CATALOG)} catalog + {ngen} generic + {args.random} random), "
          f"{args.points} points each, mp.dps=50, {dt:.1f} s")
    print("  limbs: " + ", ".join(f"{k} {v}" for k, v in sorted(status.items())))
    decisions = sum(total[k] for k in ("zero products", "non-zero products", "wrench reciprocity", "actuation visible", "conditions", "dependency vectors"))
    for k in ("zero products", "non-zero products", "wrench reciprocity", "actuation visible", "conditions",
              "dependency vectors"):
        print(f"  {k:<22} {total[k]:>7}")
    print(f"  decisions audited      {decisions:>7}   (dependency point checks {total['dependency checks']})")

    print(f"  disagreements          {len(bad):>7}")
    for line in bad[:20]:
        print("  DISAGREE " + line)
    return 1 if bad else 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except Exception:  # pragma: no cover
        traceback.print_exc()
        sys.exit(3)
