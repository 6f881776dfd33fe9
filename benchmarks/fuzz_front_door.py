"""Fuzz the front door: Limb.define, parse_spec and (sampled) analyze_limb.

Every case must end in one of: a result, SpecError / ContradictionError,
GeometryError / SingularError, or a time-out of the time box.  Anything else is
UNHANDLED and printed with its input.

    cd /work/main && PYTHONPATH=. python3 benchmarks/fuzz_front_door.py --cases 10000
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

LETTERS = "RPUS" * 4 + "XrpQ1 -⊥"
OPS = ["perp", "=", "⊥", "==", "parallel", "||", "_|_", "PERP", "~", ""]
NOM_KINDS = ["a", "d", "alpha", "theta", "beta", "b", "Alpha", ""]
VALUES = [0, 1, -1, 2, 0.5, -0.25, 90, 180, 270, -90, 360, 45, 30.0, 1e300, float("nan"), float("inf"),
          True, False, "0", None, [0], 10**30, 7]


class Timeout(Exception):
    pass


def _alarm(signum, frame):
    raise Timeout()


# ---------------------------------------------------------------------------------
# random inputs
# ---------------------------------------------------------------------------------

def rand_joints(rng: random.Random) -> str:
    if rng.random() < 0.5:  # mostly valid letters, plausible lengths
        return "".join(rng.choice("RPUS") for _ in range(rng.randint(1, 4)))
    return "".join(rng.choice(LETTERS) for _ in range(rng.randint(0, 10)))


def rand_condition(rng: random.Random, n: int):
    r = rng.random()
    if r < 0.05:
        return rng.choice([None, 3, ["w1 perp w2"], b"w1 perp w2"])
    if r < 0.12:
        return rng.choice(["", "w1", "w1 perp", "perp w2", "w1 w2", "x1 perp x2", "w01 perp w2", "w1 perp w1",
                           "w100 = w2", "w1 perp w2 perp w3", "w-1 = w2", "W1 PERP W2", " w1  ⊥  w3 "])
    i = rng.randint(0, n + 3)  # includes missing axes
    k = rng.randint(0, n + 3)
    return f"w{i} {rng.choice(OPS[:7] if rng.random() < 0.9 else OPS)} w{k}"


def rand_conditions(rng: random.Random, n: int) -> list:
    mode = rng.random()
    if mode < 0.3:
        return []
    conds = [rand_condition(rng, n) for _ in range(rng.randint(1, 5))]
    if mode < 0.45 and conds:  # redundant: repeat one
        conds.append(rng.choice(conds))
    elif mode < 0.6 and n >= 1:  # contradictory pair
        i = rng.randint(0, n)
        conds += [f"w{i} perp w{i + 1}", f"w{i} = w{i + 1}"]
    return conds


def rand_nominal(rng: random.Random, n: int):
    r = rng.random()
    if r < 0.4:
        return None
    if r < 0.43:
        return rng.choice([{1: 0}, {"a1": "x"}, {"": 0}])
    nom = {}
    for _ in range(rng.randint(1, 4)):
        key = f"{rng.choice(NOM_KINDS)}{rng.randint(0, n + 3)}"
        nom[key] = rng.choice(VALUES)
    return nom


def rand_actuated(rng: random.Random, n: int):
    r = rng.random()
    if r < 0.3:
        return None
    if r < 0.9:
        return rng.randint(1, max(n, 1))
    return rng.choice([0, -1, n + 1, 99, True, "1", 1.0])


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if v != v else ("inf" if v == float("inf") else repr(v))
    if isinstance(v, (int,)):
        return str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return '"None"'


def rand_toml(rng: random.Random) -> str:
    lines = []
    if rng.random() < 0.95:
        mname = rng.choice(["3-RPS", "m", "", "x" * 70, "a\u0001b", "ok mech"])
        lines.append("name = " + toml_value(mname))
    for _ in range(rng.randint(0 if rng.random() < 0.05 else 1, 4)):
        lines.append("[[limbs]]")
        joints = rand_joints(rng)
        n = len(joints)
        if rng.random() < 0.3:
            lines.append(f"catalog = {toml_value(rng.choice(['RPS', 'ups', 'PRS', 'UP', 'nope', 'UPU']))}")
        if rng.random() < 0.8:
            lines.append(f"joints = {toml_value(joints)}")
        if rng.random() < 0.7:
            a = rand_actuated(rng, n)
            if a is not None:
                lines.append(f"actuated = {toml_value(a)}")
        if rng.random() < 0.6:
            conds = [c if isinstance(c, (str, int)) else "w1 perp w2" for c in rand_conditions(rng, n)]
            lines.append(f"conditions = {toml_value(conds)}")
        nom = rand_nominal(rng, n)
        if isinstance(nom, dict) and rng.random() < 0.6:
            items = ", ".join(f"{k} = {toml_value(v)}" for k, v in nom.items()
                              if isinstance(k, str) and k.isidentifier() and v is not None)
            lines.append(f"nominal = {{ {items} }}")
        if rng.random() < 0.4:
            lines.append(f"copies = {toml_value(rng.choice([1, 2, 3, 6, 0, 13, -1, 'x', 2.5]))}")
        if rng.random() < 0.1:
            lines.append(f"{rng.choice(['joint', 'extra', 'Name'])} = 1")
    text = "\n".join(lines) + "\n"
    g = rng.random()
    if g < 0.15:  # truncate
        text = text[: rng.randint(0, len(text))]
    elif g < 0.3:  # garble bytes
        chars = list(text)
        for _ in range(rng.randint(1, 5)):
            if chars:
                chars[rng.randrange(len(chars))] = rng.choice('[]{}="\\\x00\n#,=\ufeff\U0001F600')
        text = "".join(chars)
    elif g < 0.33:
        text = "[" * 5000 + text
    return text


def make_case(seed: int):
    rng = random.Random(seed)
    if rng.random() < 0.35:
        return ("toml", rand_toml(rng))
    joints = rand_joints(rng)
    n = len(joints)
    if rng.random() < 0.4:  # mostly-valid cases, so that many reach a result
        kinds = sum((2 if c == "U" else 3 if c == "S" else 1 for c in joints), 0)
        conds = []
        for _ in range(rng.randint(0, 3)):
            i = rng.randint(0, kinds)
            k = i + 1 if rng.random() < 0.7 else rng.randint(0, kinds + 1)
            if i != k:
                conds.append(f"w{i} {rng.choice(['perp', '='])} w{k}")
        act = rng.randint(1, kinds) if kinds and rng.random() < 0.7 else None
        return ("define", joints, act, conds, None)
    return ("define", joints, rand_actuated(rng, n), rand_conditions(rng, n), rand_nominal(rng, n))


# ---------------------------------------------------------------------------------
# one case
# ---------------------------------------------------------------------------------

def run_case(args):
    seed, analyze_fraction, box = args
    from symcal.errors import ContradictionError, GeometryError, SingularError, SpecError
    from symcal.identifiability import analyze_limb
    from symcal.limbs import Limb
    from symcal.specs import parse_spec

    case = make_case(seed)
    rng = random.Random(seed ^ 0x5EED)
    stage = "parse"
    try:
        if case[0] == "toml":
            mech = parse_spec(case[1], source="<fuzz>")
            limbs = list(mech.distinct_limbs())
        else:
            _, joints, actuated, conditions, nominal = case
            limbs = [Limb.define(joints, actuated, conditions, nominal)]
        if rng.random() < analyze_fraction:
            stage = "analyze"
            signal.setitimer(signal.ITIMER_REAL, box)
            try:
                for limb in limbs:
                    analyze_limb(limb)
            finally:
                signal.setitimer(signal.ITIMER_REAL, 0)
            return ("result+analyzed", seed, None)
        return ("result", seed, None)
    except Timeout:
        return ("time-out", seed, None)
    except ContradictionError:
        return ("ContradictionError", seed, None)
    except SpecError:
        return ("SpecError", seed, None)
    except SingularError:
        return ("SingularError", seed, None)
    except GeometryError:
        return ("GeometryError", seed, None)
    except BaseException as exc:  # noqa: BLE001 - that is the point
        signal.setitimer(signal.ITIMER_REAL, 0)
        tb = traceback.extract_tb(exc.__traceback__)[-1]
        where = f"{os.path.relpath(tb.filename)}:{tb.lineno} in {tb.name}"
        return ("UNHANDLED", seed, f"[{stage}] {type(exc).__name__}: {exc} at {where}")


def _init():
    signal.signal(signal.SIGALRM, _alarm)
    sys.setrecursionlimit(10000)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=10000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--analyze-fraction", type=float, default=0.1, help="fraction of accepted cases sent to analyze_limb")
    ap.add_argument("--box", type=float, default=3.0, help="time box per analyze_limb case, seconds")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--show", type=int, default=5)
    args = ap.parse_args(argv)

    t0 = time.perf_counter()
    jobs = [(args.seed * 10**7 + i, args.analyze_fraction, args.box) for i in range(args.cases)]
    counts = collections.Counter()
    unhandled = []
    ctx = mp.get_context("fork")
    with ctx.Pool(args.workers, initializer=_init, maxtasksperchild=500) as pool:
        for outcome, seed, info in pool.imap_unordered(run_case, jobs, chunksize=20):
            counts[outcome] += 1
            if outcome == "UNHANDLED":
                unhandled.append((seed, info))
    dt = time.perf_counter() - t0

    print(f"fuzz_front_door: {args.cases} cases, seed {args.seed}, {args.workers} workers, {dt:.1f} s")
    groups = {
        "result": counts["result"] + counts["result+analyzed"],
        "  of which analyzed (analyze_limb ok)": counts["result+analyzed"],
        "SpecError/ContradictionError": counts["SpecError"] + counts["ContradictionError"],
        "  of which ContradictionError": counts["ContradictionError"],
        "GeometryError/SingularError": counts["GeometryError"] + counts["SingularError"],
        "  of which SingularError": counts["SingularError"],
        "time-out": counts["time-out"],
        "UNHANDLED": counts["UNHANDLED"],
    }
    for k, v in groups.items():
        print(f"  {k:<40} {v:>6}")
    for seed, info in sorted(unhandled)[: args.show]:
        print(f"UNHANDLED seed={seed} input={make_case(seed)!r}\n    {info}")
    return 1 if unhandled else 0


if __name__ == "__main__":
    sys.exit(main())
