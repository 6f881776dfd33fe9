"""TOML specs: good specs build the right mechanism; every bad spec raises a
SpecError (or ContradictionError) with one line naming the file and the key."""

from __future__ import annotations

import json
import textwrap

import pytest
import sympy as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from symcal.errors import ContradictionError, SpecError
from symcal.model.catalog import catalog_limb
from symcal.model.limbs import Limb
from symcal.model.mechanisms import Mechanism, catalog_mechanism
from symcal.model.specs import LIMB_KEYS
from symcal.targets import load_spec, parse_spec
from symcal.targets import resolve

PRS3 = """\
name = "3-PRS"
[[limbs]]
joints = "PRS"
actuated = 1
conditions = ["w1 perp w2", "w2 = w3", "w3 perp w4", "w4 perp w5"]
copies = 3
"""

TRICEPT = """\
name = "3-UPS&UP"

[[limbs]]
joints = "UPS"
actuated = 3
conditions = ["w1 perp w2", "w2 perp w3", "w3 = w4", "w4 perp w5", "w5 perp w6"]
nominal = { a2 = 0, d2 = 0, a3 = 0, d4 = 0 }
copies = 3

[[limbs]]
joints = "UP"
conditions = ["w1 perp w2", "w2 perp w3"]
nominal = { a2 = 0, d2 = 0 }
"""


def spec(text: str) -> Mechanism:
    return parse_spec(textwrap.dedent(text), source="spec.toml")


def bad(text: str, *fragments: str, exc: type = SpecError, source: str = "spec.toml") -> str:
    """Assert the spec fails with exactly ``exc`` and a one-line message naming
    the source and every fragment; return the message."""
    with pytest.raises(SpecError) as info:
        parse_spec(textwrap.dedent(text), source=source)
    assert type(info.value) is exc, (type(info.value), str(info.value))
    msg = str(info.value)
    assert "\n" not in msg and "\r" not in msg, msg
    assert msg.startswith(source + ":"), msg
    for f in fragments:
        assert f in msg, (f, msg)
    return msg


# ---------------------------------------------------------------------------------------
# good specs
# ---------------------------------------------------------------------------------------

def test_3prs_explicit_conditions():
    m = parse_spec(PRS3, source="3prs.toml")
    assert isinstance(m, Mechanism)
    assert m.name == "3-PRS" and m.dof == 3
    assert [l.name for l in m.limbs] == ["L1:PRS", "L2:PRS", "L3:PRS"]
    limb = m.limbs[0]
    assert limb.kinds == ("P", "R", "R", "R", "R") and limb.actuated == 1
    assert limb.fixed["alpha1"] == sp.pi / 2 and limb.fixed["alpha2"] == 0
    # explicit conditions equal to the catalog's and no nominal: the catalog's coincidences, and a note saying so
    assert limb.fixed["a1"] == 0 and limb.fixed["d2"] == 0 and limb.fixed["d3"] == 0
    assert limb.fixed_by["a1"] == "catalog PRS coincidence"
    assert limb == catalog_limb("PRS")
    assert m == catalog_mechanism("3-PRS")
    assert len(limb.notes) == 1 and "catalog limb PRS's" in limb.notes[0] and "are used" in limb.notes[0]


def test_3prs_catalog_conditions_when_omitted_equals_builtin():
    m = spec("""
        name = "3-PRS"
        [[limbs]]
        joints = "PRS"
        actuated = 1
        copies = 3
    """)
    assert m == catalog_mechanism("3-PRS")
    assert m.limbs[0].fixed["a1"] == 0 and m.limbs[0].fixed["d3"] == 0


def test_tricept_by_hand_equals_builtin():
    m = parse_spec(TRICEPT, source="tricept.toml")
    ref = catalog_mechanism("tricept")
    assert m == ref
    assert [l.name for l in m.limbs] == [l.name for l in ref.limbs] == ["L1:UPS", "L2:UPS", "L3:UPS", "L4:UP"]
    assert m.limbs[3].actuated is None and m.dof == 3


def test_catalog_references():
    m = spec("""
        name = "tricept"
        [[limbs]]
        catalog = "ups"
        copies = 3
        [[limbs]]
        catalog = "UP"
    """)
    assert m.limbs == catalog_mechanism("3-UPS&UP").limbs
    assert [l.name for l in m.limbs] == ["L1:UPS", "L2:UPS", "L3:UPS", "L4:UP"]


def test_catalog_actuated_override_and_redundant_joints():
    m = spec("""
        name = "3-RPS, R actuated"
        [[limbs]]
        catalog = "RPS"
        joints = "RPS"
        actuated = 1
        copies = 3
    """)
    assert all(l.actuated == 1 for l in m.limbs)
    assert m.limbs[0] == catalog_limb("RPS", 1)


def test_nominal_override_merges_on_catalog():
    m = spec("""
        name = "3-RPS"
        [[limbs]]
        catalog = "RPS"
        nominal = { d1 = 0.25, a3 = 0, theta6 = 90 }
        copies = 3
    """)
    fixed = m.limbs[0].fixed
    assert fixed["d1"] == sp.Rational(1, 4)
    assert fixed["theta6"] == sp.pi / 2
    assert fixed["a1"] == 0 and fixed["a2"] == 0 and fixed["d3"] == 0  # catalog ones kept
    assert m.limbs[0].fixed_by["d1"] == "given"


def test_nominal_with_explicit_conditions_only_users():
    m = spec("""
        name = "3-PRS"
        [[limbs]]
        joints = "PRS"
        actuated = 1
        conditions = ["w1 perp w2", "w2 = w3", "w3 perp w4", "w4 perp w5"]
        nominal = { a1 = 0, alpha0 = -90, d0 = 3 }
        copies = 3
    """)
    fixed = m.limbs[0].fixed
    assert fixed["a1"] == 0 and fixed["alpha0"] == -sp.pi / 2 and fixed["d0"] == 3
    assert "d3" not in fixed and "d2" not in fixed


def test_limb_names_numbered_across_mechanism():
    m = spec("""
        name = "mixed"
        [[limbs]]
        catalog = "UPS"
        name = "front leg"
        [[limbs]]
        catalog = "UPS"
        copies = 2
        name = "rear ⊥ leg"
        [[limbs]]
        catalog = "UP"
    """)
    assert [l.name for l in m.limbs] == ["L1:front leg", "L2:rear ⊥ leg", "L3:rear ⊥ leg", "L4:UP"]


def test_passive_limb_and_unicode_condition_syntax():
    m = spec("""
        name = "6-UPS"
        [[limbs]]
        joints = "UPS"
        actuated = 3
        conditions = ["w1 ⊥ w2", "w2 _|_ w3", "w3 || w4", "W4 PERP W5", "w5 perp w6"]
        nominal = { a2 = 0, d2 = 0, a3 = 0, d4 = 0 }
        copies = 6
    """)
    assert m == catalog_mechanism("6-UPS")


def test_load_spec_and_resolve_file(tmp_path):
    p = tmp_path / "tricept.toml"
    p.write_text(TRICEPT, encoding="utf-8")
    assert load_spec(p) == catalog_mechanism("tricept")
    assert load_spec(str(p)) == catalog_mechanism("tricept")
    assert resolve(str(p)) == catalog_mechanism("tricept")
    assert resolve(p) == catalog_mechanism("tricept")
    bom = tmp_path / "bom.toml"
    bom.write_bytes(b"\xef\xbb\xbf" + TRICEPT.encode())
    assert load_spec(bom) == catalog_mechanism("tricept")


def test_resolve_builtins():
    assert resolve("tricept") == catalog_mechanism("3-UPS&UP")
    assert resolve("TriCept").name == "3-UPS&UP"
    assert resolve("3-prs") == catalog_mechanism("3-PRS")
    assert resolve("hexapod").name == "6-UPS"
    limb = resolve("RPS")
    assert isinstance(limb, Limb) and limb == catalog_limb("RPS")
    assert isinstance(resolve("ups"), Limb)


def test_resolve_unknown(tmp_path):
    missing = tmp_path / "nope.toml"
    with pytest.raises(SpecError) as info:
        resolve(str(missing))
    msg = str(info.value)
    assert type(info.value) is SpecError and "\n" not in msg
    assert "nope.toml" in msg and "does not exist" in msg
    for name in ("3-RPS", "3-UPS&UP", "tricept", "RPS", "UPU"):
        assert name in msg
    with pytest.raises(SpecError, match="does not exist"):
        resolve("")


# ---------------------------------------------------------------------------------------
# bad files
# ---------------------------------------------------------------------------------------

def _file_error(path) -> str:
    with pytest.raises(SpecError) as info:
        load_spec(path)
    assert type(info.value) is SpecError
    msg = str(info.value)
    assert "\n" not in msg and str(path) in msg
    return msg


def test_file_not_found(tmp_path):
    assert "not found" in _file_error(tmp_path / "missing.toml")


def test_directory_instead_of_file(tmp_path):
    assert "directory" in _file_error(tmp_path)


def test_non_utf8_file(tmp_path):
    p = tmp_path / "latin1.toml"
    p.write_bytes('name = "Gr\xfc\xdfe"\n'.encode("latin-1"))
    msg = _file_error(p)
    assert "UTF-8" in msg and "line 1" in msg


def test_syntax_error_in_file(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text('name = "x"\n[[limbs]\njoints = "UPS"\n', encoding="utf-8")
    msg = _file_error(p)
    assert "TOML syntax error" in msg and "line 2" in msg


def test_source_with_newline_stays_one_line():
    with pytest.raises(SpecError) as info:
        parse_spec("x = 1", source="evil\nname.toml")
    assert "\n" not in str(info.value) and "evil" in str(info.value)


# ---------------------------------------------------------------------------------------
# bad specs
# ---------------------------------------------------------------------------------------

LIMB_OK = '[[limbs]]\ncatalog = "UPS"\ncopies = 6\n'


@pytest.mark.parametrize(
    "text, fragments",
    [
        ('name = "x"\n[[limbs]\n', ("TOML syntax error", "line 2", "column")),
        ('name = "x\n', ("TOML syntax error", "line 1")),
        ('name = "x"\nname = "y"\n', ("TOML syntax error",)),
        ("a = " + "[" * 3000 + "]" * 3000, ("TOML syntax error", "nested")),
        ("a = " + "1" * 5000, ("TOML syntax error",)),
        ('name = "x"\n' + LIMB_OK + "colour = 1\n", ('unknown key "colour"', "allowed:", "joints", "copies")),
        ('name = "x"\ncolour = 1\n' + LIMB_OK, ('unknown key "colour"', "allowed: name, limbs")),
        ('name = "x"\n[[limbs]]\njoint = "UPS"\n', ("limbs[1]", 'unknown key "joint"', "did you mean 'joints'")),
        (LIMB_OK, ('missing required key "name"',)),
        ('name = 3\n' + LIMB_OK, ("name", "expected a string, got 3")),
        ('name = true\n' + LIMB_OK, ("name", "boolean")),
        ('name = ""\n' + LIMB_OK, ("name", "non-empty")),
        ('name = "' + "x" * 65 + '"\n' + LIMB_OK, ("name", "65 characters", "64")),
        ('name = "bad\\u0007bell"\n' + LIMB_OK, ("name", "control character U+0007")),
        ('name = "bad\\nline"\n' + LIMB_OK, ("name", "control character U+000A")),
        ('name = "rtl\\u202Eoverride"\n' + LIMB_OK, ("name", "U+202E")),
        ('name = "x"\n', ('missing required key "limbs"',)),
        ('name = "x"\nlimbs = []\n', ("limbs", "empty")),
        ('name = "x"\nlimbs = "UPS"\n', ("limbs", "array of tables", '"UPS"')),
        ('name = "x"\n[limbs]\njoints = "UPS"\n', ("limbs", "array of tables", "a table")),
        ('name = "x"\nlimbs = [1, 2]\n', ("limbs[1]", "expected a table")),
        ('name = "x"\n[[limbs]]\nactuated = 3\n', ("limbs[1]", 'missing required key "joints"')),
        ('name = "x"\n[[limbs]]\njoints = 5\n', ("limbs[1].joints", "joint string", "got 5")),
        ('name = "x"\n[[limbs]]\njoints = "UPX"\n', ("limbs[1].joints", "unknown joint letter 'X'")),
        ('name = "x"\n[[limbs]]\njoints = ""\n', ("limbs[1].joints", "non-empty")),
        ('name = "x"\n[[limbs]]\njoints = "UUUU"\n', ("limbs[1].joints", "at most 6")),
        ('name = "x"\n[[limbs]]\njoints = "' + "R" * 500 + '"\n', ("limbs[1].joints", "500 letters")),
        ('name = "x"\n[[limbs]]\njoints = "UPS"\nactuated = "x"\n',
         ('limbs[1].actuated: expected an integer joint index, got "x"',)),
        ('name = "x"\n[[limbs]]\njoints = "UPS"\nactuated = true\n', ("limbs[1].actuated", "boolean")),
        ('name = "x"\n[[limbs]]\njoints = "UPS"\nactuated = 3.0\n', ("limbs[1].actuated", "got 3.0")),
        ('name = "x"\n[[limbs]]\njoints = "UPS"\nactuated = 7\n', ("limbs[1].actuated", "out of range 1..6")),
        ('name = "x"\n[[limbs]]\njoints = "UPS"\nactuated = 0\n', ("limbs[1].actuated", "out of range")),
        ('name = "x"\n[[limbs]]\njoints = "UPS"\nconditions = "w1 perp w2"\n',
         ("limbs[1].conditions", "array of strings")),
        ('name = "x"\n[[limbs]]\njoints = "UPS"\nconditions = ["w1 perp w2", 3]\n',
         ("limbs[1].conditions[2]", "got 3")),
        ('name = "x"\n[[limbs]]\njoints = "UPS"\nconditions = ["w1 across w2"]\n',
         ("limbs[1].conditions[1]", "cannot parse condition")),
        ('name = "x"\n[[limbs]]\njoints = "UPS"\nconditions = ["w2 = w2"]\n',
         ("limbs[1].conditions[1]", "itself")),
        ('name = "x"\n[[limbs]]\njoints = "UPS"\nconditions = ["w1 perp w9"]\n',
         ("limbs[1].conditions[1]", "w9", "w0..w7")),
        ('name = "x"\n[[limbs]]\njoints = "UPS"\nconditions = ["' + "w" * 500 + '"]\n',
         ("limbs[1].conditions[1]", "too long")),
        ('name = "x"\n[[limbs]]\njoints = "UPS"\ncopies = 0\n', ("limbs[1].copies", "1..12")),
        ('name = "x"\n[[limbs]]\njoints = "UPS"\ncopies = 13\n', ("limbs[1].copies", "1..12", "13")),
        ('name = "x"\n[[limbs]]\njoints = "UPS"\ncopies = -1\n', ("limbs[1].copies",)),
        ('name = "x"\n[[limbs]]\njoints = "UPS"\ncopies = true\n', ("limbs[1].copies", "positive integer", "boolean")),
        ('name = "x"\n[[limbs]]\njoints = "UPS"\ncopies = "3"\n', ("limbs[1].copies", '"3"')),
        ('name = "x"\n[[limbs]]\ncatalog = "UPS"\ncopies = 12\n[[limbs]]\ncatalog = "UP"\n',
         ("limbs", "13 limbs", "at most 12")),
        ('name = "x"\n[[limbs]]\ncatalog = "UP"\n[[limbs]]\ncatalog = "UPS"\ncopies = 12\n',
         ("limbs[2].copies", "13 limbs")),
        ('name = "x"\n[[limbs]]\njoints = "UPS"\nnominal = 0\n', ("limbs[1].nominal", "table of numbers", "got 0")),
        ('name = "x"\n[[limbs]]\njoints = "UPS"\nnominal = { a2 = "0" }\n', ("limbs[1].nominal.a2", "number", '"0"')),
        ('name = "x"\n[[limbs]]\njoints = "UPS"\nnominal = { a2 = false }\n', ("limbs[1].nominal.a2", "boolean")),
        ('name = "x"\n[[limbs]]\njoints = "UPS"\nnominal = { a2 = nan }\n', ("limbs[1].nominal.a2", "finite")),
        ('name = "x"\n[[limbs]]\njoints = "UPS"\nnominal = { a2 = inf }\n', ("limbs[1].nominal.a2", "finite")),
        ('name = "x"\n[[limbs]]\njoints = "UPS"\nnominal = { a2 = [0] }\n', ("limbs[1].nominal.a2", "an array")),
        ('name = "x"\n[[limbs]]\njoints = "UPS"\nnominal = { a2 = { b = 1 } }\n', ("limbs[1].nominal.a2", "a table")),
        ('name = "x"\n[[limbs]]\njoints = "UPS"\nnominal = { gamma2 = 0 }\n', ("limbs[1].nominal", '"gamma2"')),
        ('name = "x"\n[[limbs]]\njoints = "UPS"\nnominal = { a02 = 0 }\n', ("limbs[1].nominal", '"a02"')),
        ('name = "x"\n[[limbs]]\njoints = "UPS"\nnominal = { "a2\\n" = 0 }\n', ("limbs[1].nominal", '"a2\\n"')),
        ('name = "x"\n[[limbs]]\njoints = "UPS"\nnominal = { a9 = 0 }\n', ("limbs[1].nominal.a9", "out of range")),
        ('name = "x"\n[[limbs]]\njoints = "UPS"\nnominal = { d3 = 0 }\n', ("limbs[1].nominal.d3", "variable of joint 3")),
        ('name = "x"\n[[limbs]]\njoints = "UPS"\nnominal = { alpha2 = 45 }\n', ("limbs[1].nominal.alpha2", "multiples of 90")),
        ('name = "x"\n[[limbs]]\njoints = "UPS"\nnominal = { beta2 = 1 }\n', ("limbs[1].nominal.beta2", "must be 0")),
        ('name = "x"\n[[limbs]]\njoints = "UPS"\nname = 7\n', ("limbs[1].name", "expected a string")),
        ('name = "x"\n[[limbs]]\njoints = "UPS"\nname = "' + "n" * 100 + '"\n', ("limbs[1].name", "64")),
        ('name = "x"\n[[limbs]]\njoints = "UPS"\nname = "tab\\there"\n', ("limbs[1].name", "U+0009")),
        ('name = "x"\n[[limbs]]\ncatalog = "XYZ"\n', ("limbs[1].catalog", '"XYZ"', "RPS, UPS")),
        ('name = "x"\n[[limbs]]\ncatalog = 1\n', ("limbs[1].catalog", "got 1")),
        ('name = "x"\n[[limbs]]\ncatalog = "RPS"\njoints = "UPS"\n', ("limbs[1].joints", "differs from catalog limb RPS")),
        ('name = "x"\n[[limbs]]\ncatalog = "UPS"\nactuated = 9\n', ("limbs[1].actuated", "out of range")),
        # Mechanism.define errors, re-raised with the file and "limbs"
        ('name = "x"\n[[limbs]]\ncatalog = "UP"\n', ("limbs", "no limb is actuated")),
        ('name = "x"\n[[limbs]]\ncatalog = "RPS"\ncopies = 2\n', ("limbs", "DOF does not follow")),
        ('name = "x"\n[[limbs]]\ncatalog = "UPS"\ncopies = 6\n[[limbs]]\ncatalog = "UP"\n'
         '[[limbs]]\ncatalog = "UP"\n', ("limbs", "DOF")),
        ('name = "x"\n' + '[[limbs]]\ncatalog = "UP"\n' * 13, ("limbs", "13 limb tables")),
    ],
)
def test_bad_spec(text, fragments):
    bad(text, *fragments)


def test_bad_limb_index_counts_from_one():
    msg = bad(
        'name = "x"\n[[limbs]]\ncatalog = "UPS"\n[[limbs]]\njoints = "UPS"\nactuated = "x"\n',
        'limbs[2].actuated: expected an integer joint index, got "x"',
    )
    assert msg == 'spec.toml: limbs[2].actuated: expected an integer joint index, got "x"'


@pytest.mark.parametrize(
    "text, fragments",
    [
        # adjacent conditions contradict each other
        ('[[limbs]]\njoints = "RPS"\nconditions = ["w1 perp w2", "w2 = w1"]\n', ("limbs[1]", "contradict")),
        # nominal alpha contradicts a condition
        ('[[limbs]]\njoints = "RPS"\nconditions = ["w1 perp w2"]\nnominal = { alpha1 = 0 }\n',
         ("limbs[1]", "alpha1")),
        # nominal contradicts the U joint (axes intersect: a1 = 0)
        ('[[limbs]]\njoints = "UPS"\nnominal = { a1 = 5 }\n', ("limbs[1].nominal.a1", "contradicts")),
        # a far condition a revolute joint turns away
        ('[[limbs]]\njoints = "RRR"\nconditions = ["w1 perp w2", "w1 = w3"]\n', ("limbs[1]", "cannot hold at every configuration")),
    ],
)
def test_contradictions_keep_class(text, fragments):
    bad('name = "x"\n' + text, *fragments, exc=ContradictionError)


def test_contradiction_in_second_limb_is_located():
    bad(
        'name = "x"\n[[limbs]]\ncatalog = "UPS"\ncopies = 3\n'
        '[[limbs]]\njoints = "UP"\nconditions = ["w1 perp w2", "w1 = w2"]\n',
        "limbs[2]",
        exc=ContradictionError,
    )


def test_non_str_text():
    with pytest.raises(SpecError, match="str"):
        parse_spec(b'name = "x"')  # type: ignore[arg-type]


# ---------------------------------------------------------------------------------------
# fuzzing: never anything but a Mechanism or a SpecError
# ---------------------------------------------------------------------------------------

def _check_total(text: str) -> None:
    try:
        m = parse_spec(text, source="fuzz.toml")
    except SpecError as e:
        msg = str(e)
        assert msg.startswith("fuzz.toml:") and "\n" not in msg and "\r" not in msg, msg
    else:
        assert isinstance(m, Mechanism)


@settings(deadline=None, max_examples=200)
@given(st.text(max_size=300))
def test_fuzz_random_text(text):
    _check_total(text)


def _tstr(text: str) -> str:
    return json.dumps(text, ensure_ascii=False).replace("\x7f", "\\u007f")


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value) if value == value else "nan"
    if isinstance(value, str):
        return _tstr(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return "{" + ", ".join(f"{_tstr(k)} = {_toml(v)}" for k, v in value.items()) + "}"


_scalars = (
    st.integers(-20, 20)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.booleans()
    | st.text(max_size=12)
    | st.sampled_from(["UPS", "RPS", "UP", "PRS", "RRR", "PP", "ups", "w1 perp w2", "w2 = w3", "w1 perp w4"])
)
_values = st.recursive(_scalars, lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=6), c, max_size=3),
                       max_leaves=8)
_conditions = st.lists(
    st.builds(lambda i, op, k: f"w{i} {op} w{k}", st.integers(0, 7), st.sampled_from(["perp", "=", "||"]), st.integers(0, 7)),
    max_size=5,
)
_nominal = st.dictionaries(
    st.builds(lambda k, j: f"{k}{j}", st.sampled_from(["a", "d", "alpha", "theta", "beta", "x"]), st.integers(0, 8)),
    st.sampled_from([0, 1, 90, -90, 45, 0.5, True, "0"]),
    max_size=4,
)
def _mostly(usual, other, tenths: int = 8):
    """``usual`` about ``tenths``/10 of the time, else ``other``."""
    return st.integers(0, 9).flatmap(lambda i: usual if i < tenths else other)


def _rarely(strategy):
    """Usually absent (None), sometimes the strategy's value."""
    return _mostly(st.none(), strategy)


def _table(**fields):
    return st.fixed_dictionaries(fields).map(lambda d: {k: v for k, v in d.items() if v is not None})


_limb_table = _table(
    joints=_mostly(st.sampled_from(["UPS", "RPS", "UP", "PRS", "PUS", "SPR", "RRR", "PPR", "UU", "X", ""]),
                   st.none() | _values),
    catalog=_rarely(st.sampled_from(["UPS", "rps", "UP", "PRS", "nope"]) | _values),
    actuated=_mostly(st.integers(-1, 7), st.none() | _values),
    conditions=_mostly(_conditions, st.none() | _values, 6),
    copies=_mostly(st.integers(-1, 13), st.none() | _values, 6),
    nominal=_rarely(_mostly(_nominal, _values)),
    name=_rarely(st.text(max_size=70) | _values),
    extra=_mostly(st.none(), _values, 9),
)
_spec = _table(
    name=_mostly(st.sampled_from(["m", "3-UPS", "Tricept ⊥"]), st.text(max_size=70) | _values | st.none(), 9),
    limbs=_mostly(st.lists(_limb_table, min_size=1, max_size=4), st.lists(_limb_table, max_size=4) | _values, 9),
    other=_mostly(st.none(), _values, 9),
)


def _dump(doc: dict) -> str:
    lines = [f"{_tstr(k)} = {_toml(v)}" for k, v in doc.items() if k != "limbs"]
    limbs = doc.get("limbs")
    if isinstance(limbs, list) and all(isinstance(t, dict) for t in limbs) and limbs:
        for t in limbs:
            lines.append("[[limbs]]")
            lines += [f"{_tstr(k)} = {_toml(v)}" for k, v in t.items()]
    elif "limbs" in doc:
        lines.insert(0, f"limbs = {_toml(limbs)}")
    return "\n".join(lines) + "\n"


@settings(deadline=None, max_examples=200, suppress_health_check=[HealthCheck.too_slow])
@given(_spec, st.lists(st.tuples(st.integers(0, 10_000), st.sampled_from(["", "\n", "[", "]", '"', "=", "\x00", "é", "#"])),
                       max_size=1) | st.just([]) | st.just([]))
def test_fuzz_structured_specs(doc, edits):
    text = _dump(doc)
    for pos, ins in edits:  # garble a little: replace one character
        pos %= len(text) + 1
        text = text[:pos] + ins + text[pos + 1:]
    _check_total(text)


@settings(deadline=None, max_examples=200)
@given(st.sampled_from([PRS3, TRICEPT]), st.lists(st.tuples(st.integers(0, 10_000), st.text(max_size=3)), min_size=1, max_size=3))
def test_fuzz_mutated_good_specs(text, edits):
    for pos, ins in edits:
        pos %= len(text) + 1
        text = text[:pos] + ins + text[pos + 1:]
    _check_total(text)


def test_limb_keys_documented():
    assert set(LIMB_KEYS) == {"joints", "catalog", "actuated", "conditions", "copies", "nominal", "name",
                              # the machine's geometry (general and compact form)
                              "axes", "home_reading", "base_joints", "platform_joints", "base_axes", "rod_length",
                              "crank_joints",
                              # conditions held by the mechanism's closure (issue 15)
                              "held"}
