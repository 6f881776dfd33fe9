"""Fuzz the front door: Limb.define, parse_spec and (sampled) analyze_limb.

Every case must end in one of: a result, SpecError / ContradictionError,
GeometryError / SingularError, or a time-out of the time box.  Anything else is
UNHANDLED and printed with its input.

    PYTHONPATH=. python3 tools/fuzz_front_door.py --cases 10000

``--issue12`` instead runs the named command-line cases of issue 12 (wrong
answers, unbounded runs, rough edges), each in its own process with a wall-time
guard (``--timeout``, default 60 s) and an address-space cap (``--max-gb``,
default 4), and prints per case whether the expectation holds, the wall time
and the peak resident memory (``ru_maxrss`` of the process), then the counts:

    PYTHONPATH=. python3 tools/fuzz_front_door.py --issue12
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
    from symcal.derive.identifiability import analyze_limb
    from symcal.model.limbs import Limb
    from symcal.targets import parse_spec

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


# ---------------------------------------------------------------------------------
# issue 12: named command-line cases
# ---------------------------------------------------------------------------------

RPS_CONDITIONS = '["w1 perp w2", "w2 = w3", "w3 perp w4", "w4 perp w5"]'
UPS_CONDITIONS = '["w1 perp w2", "w2 perp w3", "w3 = w4", "w4 perp w5", "w5 perp w6"]'
SPECS = {
    "tiny.toml": f'name = "t"\n[[limbs]]\njoints = "RPS"\nactuated = 2\ncopies = 3\nconditions = {RPS_CONDITIONS}\n'
                 'nominal = { a1 = 0, a2 = 1e-35, d3 = 0 }\n',
    "third.toml": 'name = "t"\n[[limbs]]\ncatalog = "RPS"\ncopies = 3\nnominal = { d1 = 0.333333333333333 }\n',
    "angle.toml": 'name = "t"\n[[limbs]]\ncatalog = "RPS"\ncopies = 3\nnominal = { alpha0 = 90.00000000000001 }\n',
    "big.toml": 'name = "t"\n[[limbs]]\ncatalog = "RPS"\ncopies = 3\nnominal = { a2 = 1e300 }\n',
    "s.toml": 'name = "t"\n[[limbs]]\ncatalog = "RPS"\ncopies = 3\n',
    "ups6.toml": f'name = "t"\n[[limbs]]\njoints = "UPS"\nactuated = 3\ncopies = 6\nconditions = {UPS_CONDITIONS}\n',
    "p.toml": 'name = "t"\n[[limbs]]\njoints = "P"\nactuated = 1\n',
    "pppppp.toml": 'name = "t"\n' + '[[limbs]]\njoints = "PPPPPP"\nactuated = 1\n' * 6,
    "s_act.toml": 'name = "t"\n[[limbs]]\njoints = "RPS"\nactuated = 4\ncopies = 3\n',
    "seventh.toml": 'name = "t"\n[[limbs]]\ncatalog = "UPS"\ncopies = 6\n[[limbs]]\njoints = "UPS"\n',
    "ups_generic.toml": 'name = "t"\n[[limbs]]\njoints = "UPS"\nactuated = 3\ncopies = 6\nconditions = []\n',
    "rps_generic.toml": 'name = "t"\n[[limbs]]\njoints = "RPS"\nactuated = 2\ncopies = 3\nconditions = []\n',
    "r6x6.toml": 'name = "t"\n[[limbs]]\njoints = "RRRRRR"\nactuated = 1\ncopies = 6\n',
}


def _json(out):
    import json

    return json.loads(out)


def _ok(code, out, err):
    return code == 0


def _refused(*fragments):
    def check(code, out, err):
        lines = [l for l in err.splitlines() if not l.startswith("[")]
        return code == 2 and len(lines) == 1 and lines[0].startswith("symcal: error:") and all(f in lines[0] for f in fragments)
    return check


def _rank(value):
    return lambda code, out, err: code == 0 and _json(out)["counts"]["rank"] == value


UR5 = ("from symcal.model.limbs import Limb; from symcal.rank.report import build_report; "
       "l = Limb.define('RRRRRR', None, [], {'alpha0':0,'alpha1':90,'alpha2':0,'alpha3':0,'alpha4':90,'alpha5':-90,"
       "'a0':0,'a1':0,'a2':-0.425,'a3':-0.392,'a4':0,'a5':0,'d1':0.089,'d2':0,'d3':0,'d4':0.109,'d5':0.095,'d6':0.082,"
       "'theta7':0,'d7':0}); r = build_report(l); sc = r['limbs'][0]['serial_check']; "
       "assert r['counts']['serial'] == r['counts']['rank'] == sc['measured_rank'] < sc['full'], (r['counts'], sc)")
SAME_SET = ("import symcal; from symcal.rank.report import build_report, format_report; from symcal.emit.latex import table_record; "
            "l = symcal.catalog_limb('RPS'); e = build_report(l)['limbs'][0]; "
            "shown = sorted(x.name for x in table_record(l).limbs[0].shown); "
            "assert 'da1' in e['verdicts'] and 'dtheta2' not in e['verdicts'] and sorted(e['verdicts']) == shown; "
            "t = format_report(build_report(l)); assert '  da1 ' in t and '  dtheta2 ' not in t")
REASONS = ("import symcal; from symcal.rank.report import build_report; "
           "e = build_report(symcal.catalog_limb('RPS'))['limbs'][0]; "
           "assert all(len(v) == len(set(v)) for v in e['unidentifiable_reasons'].values())")
FIT = ("import re, subprocess, tempfile, pathlib, symcal; from symcal.emit.latex import render_table; "
       "from symcal.rank.true_rank import true_rank; m = symcal.catalog_mechanism('6-UPS'); "
       "d = pathlib.Path(tempfile.mkdtemp()); "
       "(d / 'b.tex').write_text(render_table(symcal.analyze_mechanism(m), true_rank(m, exact_dependencies=False), body_only=True)); "
       "(d / 'doc.tex').write_text('\\\\documentclass{article}\\\\usepackage{amsmath,amssymb,array,booktabs,longtable,xcolor}"
       "\\\\begin{document}\\\\input{b}\\\\end{document}'); "
       "subprocess.run(['pdflatex', '-interaction=nonstopmode', 'doc.tex'], cwd=d, capture_output=True); "
       "log = (d / 'doc.log').read_text('latin-1'); assert 'Overfull' not in log, re.findall('Overfull.*', log)")
PLOT = ("import symcal; from symcal.numeric.plot import plot_instance; fig = plot_instance(symcal.catalog_mechanism('3-RPS')); "
        "ax = fig.axes[0]; assert len(ax.lines) >= 9 and len(ax.collections) >= 21")

ISSUE12 = [
    # name, argv (after 'symcal') or ('python', code), expectation, options
    ("rank: 3-RPS --configs 3 refused", ["analyze", "3-RPS", "--configs", "3"], _refused("too few", "use at least"), {}),
    ("rank: 3-RPS --configs 6 refused", ["analyze", "3-RPS", "--configs", "6"], _refused("too few"), {}),
    ("rank: 6-UPS --configs 8 refused", ["analyze", "6-UPS", "--configs", "8"], _refused("too few"), {}),
    ("rank: 3-RPS automatic = 39", ["analyze", "3-RPS", "--json"], _rank(39), {}),
    ("rank: 6-UPS automatic = 54", ["analyze", "6-UPS", "--json"], _rank(54), {}),
    ("rank: 3-UPS&UP automatic = 40", ["analyze", "3-UPS&UP", "--json"], _rank(40), {}),
    ("rank: 3-PRS automatic = 42", ["analyze", "3-PRS", "--json"], _rank(42), {}),
    ("rank: no Infinity in the JSON", ["analyze", "3-RPS", "--json"], lambda c, o, e: c == 0 and "Infinity" not in o and " inf" not in o, {}),
    ("rank: 6-UPS --configs 100 (the limit) works", ["analyze", "6-UPS", "--configs", "100", "--json"], _rank(54), {}),
    ("rank: --configs 500 refused", ["analyze", "3-RPS", "--configs", "500"], _refused("between 3 and 100"), {}),
    ("exact: a2 = 1e-35 is not zero (Eq. 18 48)", ["analyze", "tiny.toml", "--no-rank", "--json"],
     lambda c, o, e: c == 0 and _json(o)["counts"]["eq18"] == 48, {}),
    ("exact: a2 = 1e-35 refused by the numeric rank", ["analyze", "tiny.toml"], _refused("limbs[1].nominal.a2"), {}),
    ("exact: 0.333333333333333 stays that rational", ["analyze", "third.toml", "--no-rank", "--json"],
     lambda c, o, e: c == 0 and _json(o)["limbs"][0]["nominal_fixed"]["d1"]["value"] == "333333333333333/1000000000000000", {}),
    ("exact: alpha0 = 90.00000000000001 refused", ["analyze", "angle.toml", "--no-rank"], _refused("limbs[1].nominal.alpha0", "multiples of 90"), {}),
    ("output: table s.toml -o s.toml refused", ["table", "s.toml", "-o", "s.toml", "--no-rank"], _refused("is the input"), {"unchanged": "s.toml"}),
    ("output: emit s.toml -o ./s.toml refused", ["emit", "s.toml", "-o", "./s.toml"], _refused("is the input"), {"unchanged": "s.toml"}),
    ("counts: UR5 limb prints measured counts", ("python", UR5), _ok, {}),
    ("one set: RPS readable/JSON/LaTeX", ("python", SAME_SET), _ok, {}),
    ("coincidences: 6-UPS explicit conditions 138/78, rank 54", ["analyze", "ups6.toml", "--json"],
     lambda c, o, e: c == 0 and (_json(o)["counts"]["eq18"], _json(o)["counts"]["rank"]) == (78, 54) and _json(o)["limbs"][0]["notes"], {}),
    ("pipe: | head exits quietly", ["analyze", "RPS", "--no-rank"], lambda c, o, e: c == 141 and not e.strip(), {"close_stdout": True}),
    ("ascii: PYTHONIOENCODING=ascii", ["analyze", "RPS", "--no-rank"], lambda c, o, e: c == 0 and o.isascii() and "perp" in o,
     {"env": {"PYTHONIOENCODING": "ascii"}}),
    ("ascii: JSON", ["analyze", "RPS", "--no-rank", "--json"], lambda c, o, e: c == 0 and o.isascii() and _json(o),
     {"env": {"PYTHONIOENCODING": "ascii"}}),
    ("escape: control characters in -o", ["table", "3-RPS", "--no-rank", "-o", "x\x1b[31m/t.tex"],
     lambda c, o, e: c == 2 and "\x1b" not in e and "\\x1b" in e, {}),
    ("location: a2 = 1e300", ["analyze", "big.toml"], _refused("big.toml", "limbs[1].nominal.a2"), {}),
    ("location: joints = \"P\"", ["analyze", "p.toml"], _refused("p.toml", "limbs[1]"), {}),
    ("location: PPPPPP x6", ["analyze", "pppppp.toml"], _refused("pppppp.toml", "limbs[1]"), {}),
    ("limit: RRRRRRRRRRR (11 letters)", ["analyze", "RRRRRRRRRRR"], _refused("at most 6"), {}),
    ("fifo: refused without blocking", ["analyze", "fifo.toml"], _refused("not a regular file"), {"fifo": "fifo.toml"}),
    ("S: actuated = 4 on RPS refused", ["analyze", "s_act.toml"], _refused("limbs[1].actuated", "S joint"), {}),
    ("passive 6-DOF seventh limb explained", ["analyze", "seventh.toml"], _refused("imposes no constraint wrench"), {}),
    ("reasons: not duplicated", ("python", REASONS), _ok, {}),
    ("progress: piped after 2 s", ["analyze", "6-UPS"], lambda c, o, e: c == 0 and "[" in e and "s] " in e, {}),
    ("progress: --quiet", ["analyze", "6-UPS", "--quiet"], lambda c, o, e: c == 0 and e == "", {}),
    ("calibrate: --poses 10000 refused", ["calibrate", "3-RPS", "--simulate", "--poses", "10000"], _refused("--poses", "between 1 and"), {}),
    ("calibrate: --validation 10000 refused", ["calibrate", "3-RPS", "--simulate", "--validation", "10000"], _refused("between 1 and"), {}),
    ("latex: body-only fits a portrait article", ("python", FIT), _ok, {}),
    ("plot: joint axes and wrenches drawn", ("python", PLOT), _ok, {}),
    # the exact analysis of fully generic limbs: a result, within the guard
    ("exact: RRRRR", ["analyze", "RRRRR", "--quiet"], lambda c, o, e: c == 0, {"slow": True}),
    ("exact: UPS conditions = []", ["analyze", "ups_generic.toml", "--quiet", "--no-rank"], lambda c, o, e: c == 0, {"slow": True}),
    ("exact: RPS conditions = []", ["analyze", "rps_generic.toml", "--quiet", "--no-rank"], lambda c, o, e: c == 0, {"slow": True}),
    ("exact: RRRRRR x6", ["analyze", "r6x6.toml", "--quiet", "--no-rank"], lambda c, o, e: c == 0, {"slow": True}),
    ("budget: RRRRRR x6 in 1 s", ["analyze", "r6x6.toml", "--quiet", "--budget-seconds", "1"],
     lambda c, o, e: c == 2 and "time budget of 1 s exceeded" in e and e.count("\n") == 1, {}),
    ("budget: 50M memory", ["analyze", "6-UPS", "--quiet", "--budget-memory", "50M"],
     lambda c, o, e: c == 2 and "memory budget" in e and e.count("\n") == 1, {}),
]


def _run_guarded(argv, cwd, timeout, max_gb, env_extra=None, close_stdout=False):
    """Run one command; returns (exit code or None on time-out, stdout, stderr, seconds, peak RSS MB)."""
    import resource
    import subprocess
    import tempfile

    env = dict(os.environ)
    env.update(env_extra or {})

    def limits():
        os.setsid()
        cap = int(max_gb * (1 << 30))
        resource.setrlimit(resource.RLIMIT_AS, (cap, cap))

    with tempfile.TemporaryFile() as fo, tempfile.TemporaryFile() as fe:
        t0 = time.perf_counter()
        p = subprocess.Popen(argv, cwd=cwd, env=env, stdout=subprocess.PIPE if close_stdout else fo, stderr=fe,
                             preexec_fn=limits)
        if close_stdout:
            p.stdout.close()
        code, ru = None, None
        while True:
            pid, status, ru = os.wait4(p.pid, os.WNOHANG)
            if pid:
                code = os.waitstatus_to_exitcode(status)
                break
            if time.perf_counter() - t0 > timeout:
                os.killpg(p.pid, signal.SIGKILL)
                _, status, ru = os.wait4(p.pid, 0)
                code = None
                break
            time.sleep(0.05)
        p.returncode = code if code is not None else -9
        dt = time.perf_counter() - t0
        fo.seek(0)
        fe.seek(0)
        out = "" if close_stdout else fo.read().decode("utf-8", "replace")
        err = fe.read().decode("utf-8", "replace")
    return code, out, err, dt, ru.ru_maxrss / 1024.0


def run_issue12(timeout: float, max_gb: float, only: str | None = None) -> int:
    import tempfile

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    wrong, slow, big, rows, over_cap = [], [], [], [], []
    peak = 0.0
    with tempfile.TemporaryDirectory() as d:
        for name, text in SPECS.items():
            with open(os.path.join(d, name), "w", encoding="utf-8") as fh:
                fh.write(text)
        os.mkfifo(os.path.join(d, "fifo.toml"))
        before = {n: open(os.path.join(d, n), "rb").read() for n in SPECS}
        for name, argv, check, opts in ISSUE12:
            if only and only not in name:
                continue
            cmd = [sys.executable, "-c", argv[1]] if argv[0] == "python" else [sys.executable, "-m", "symcal", *argv]
            env = {"PYTHONPATH": root + (os.pathsep + os.environ["PYTHONPATH"] if os.environ.get("PYTHONPATH") else ""),
                   "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", **opts.get("env", {})}
            code, out, err, dt, rss = _run_guarded(cmd, d, timeout, max_gb, env, opts.get("close_stdout", False))
            try:
                good = code is not None and bool(check(code if code is not None else -9, out, err))
            except Exception:  # noqa: BLE001 - a failed expectation
                good = False
            if "unchanged" in opts:
                f = opts["unchanged"]
                good = good and open(os.path.join(d, f), "rb").read() == before[f]
            capped = code is not None and not good and (code < 0 or "MemoryError" in err) and rss > 0.5 * 1024 * max_gb
            status = "ok" if good else ("TIME-OUT" if code is None else "MEM-CAP" if capped else "WRONG")
            if code is None:
                slow.append(name)
            elif capped:  # aborted by the address-space cap (flint aborts on a failed allocation)
                over_cap.append((name, code))
            elif not good:
                wrong.append((name, code, (err.strip().splitlines() or [""])[-1][:200]))
            if rss > 2048:
                big.append(name)
            peak = max(peak, rss)
            rows.append((name, status, code, dt, rss))
            print(f"  {status:<8} {dt:6.1f} s {rss:7.0f} MB  exit {code!s:>4}  {name}", flush=True)
    print(f"fuzz_front_door --issue12: {len(rows)} cases, guard {timeout:.0f} s / {max_gb:g} GB address space")
    print(f"  wrong results: {len(wrong)}; runs over {timeout:.0f} s: {len(slow)}; aborted at the {max_gb:g} GB cap: "
          f"{len(over_cap)}; over 2 GB peak RSS: {len(big)}; largest peak RSS {peak:.0f} MB")
    for name, code, last in wrong:
        print(f"  WRONG {name} (exit {code}): {last}")
    for name in slow:
        print(f"  TIME-OUT {name}")
    for name, code in over_cap:
        print(f"  MEM-CAP {name} (exit {code})")
    return 1 if wrong else 0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=10000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--analyze-fraction", type=float, default=0.1, help="fraction of accepted cases sent to analyze_limb")
    ap.add_argument("--box", type=float, default=3.0, help="time box per analyze_limb case, seconds")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--show", type=int, default=5)
    ap.add_argument("--issue12", action="store_true", help="run the named command-line cases of issue 12 instead")
    ap.add_argument("--timeout", type=float, default=60.0, help="wall-time guard per --issue12 case, seconds")
    ap.add_argument("--max-gb", type=float, default=4.0, help="address-space cap per --issue12 case, GB")
    ap.add_argument("--only", default=None, help="run only the --issue12 cases whose name contains this")
    args = ap.parse_args(argv)
    if args.issue12:
        return run_issue12(args.timeout, args.max_gb, args.only)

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
