"""Limbs: joint strings, geometric conditions and nominal values (the built-in limbs of the
paper are :mod:`symcal.model.catalog`).

A limb is a serial chain of 1-DOF joints written as a string of ``R``
(revolute), ``P`` (prismatic), ``U`` (two intersecting orthogonal R) and ``S``
(three concurrent R, consecutive axes orthogonal), expanded to joints numbered
``1..n`` as in the paper.  Conditions between joint axes use the paper's
notation: ``w1 perp w2`` (also ``w1 ⊥ w2``) and ``w2 = w3`` (same direction;
also ``w2 parallel w3``, ``w2 || w3``).  Axis ``w0`` is the base frame's z axis
and ``w{n+1}`` the tool axis.

Nominal modified D-H + β values (Eq. 1) are sympy symbols unless a condition,
the joint type (U, S: axes meet) or the definition fixes them.  Fixed angles are
given in degrees and must be multiples of 90° (exact); lengths are exact
rationals.

>>> limb = Limb.define("RPS", actuated=2, conditions=["w1 perp w2", "w2 = w3"])
>>> limb.kinds, limb.n, limb.n_r, limb.n_p
(('R', 'P', 'R', 'R', 'R'), 5, 4, 1)
>>> limb.fixed["alpha1"], limb.fixed["a3"]
(pi/2, 0)
"""

from __future__ import annotations

import itertools
import math
import re
from dataclasses import dataclass, field
from decimal import Decimal
from fractions import Fraction
from functools import cached_property
from typing import Iterable, Mapping

import sympy as sp

from symcal.errors import ContradictionError, SpecError
from symcal.exact.ring import TrigRing
from symcal.model.parameters import KINDS, Parameter

JOINT_LETTERS = {"R": ("R",), "P": ("P",), "U": ("R", "R"), "S": ("R", "R", "R")}
MAX_JOINTS = 6
#: Longest chain of a serial robot (every joint measured; no limb wrench analysis).
#: The exact serial analysis (minimal model + rank certificate) of a generic 8-joint
#: chain takes about 40-110 s, of a real robot's (URDF: most values fixed) under a second.
MAX_SERIAL_JOINTS = 12

_COND_RE = re.compile(r"\s*w(0|[1-9][0-9]?)\s*(perp|⊥|_\|_|=|==|parallel|\|\|)\s*w(0|[1-9][0-9]?)\s*", re.IGNORECASE)
_PERP = {"perp", "⊥", "_|_"}


@dataclass(frozen=True, order=True)
class Condition:
    """A geometric condition between the directions of two axes ``w_i``, ``w_k``."""

    i: int
    k: int
    kind: str  # "perp" | "parallel"

    def __str__(self) -> str:
        return f"w{self.i} ⊥ w{self.k}" if self.kind == "perp" else f"w{self.i} = w{self.k}"

    @property
    def ascii(self) -> str:
        return f"w{self.i} perp w{self.k}" if self.kind == "perp" else f"w{self.i} = w{self.k}"

    @classmethod
    def parse(cls, text: str) -> "Condition":
        if not isinstance(text, str):
            raise SpecError(f"a condition must be a string like 'w1 perp w2', got {text!r}")
        m = _COND_RE.fullmatch(text)
        if not m:
            raise SpecError(f"cannot parse condition {text!r} (expected 'wI perp wK' or 'wI = wK')")
        i, op, k = int(m.group(1)), m.group(2).lower(), int(m.group(3))
        if i == k:
            raise SpecError(f"condition {text!r} relates an axis to itself")
        kind = "perp" if op in _PERP else "parallel"
        return cls(min(i, k), max(i, k), kind)


def spherical_joint_of(joints: str, j: int) -> tuple[int, int] | None:
    """The expanded axes ``(first, last)`` of the S joint that 1-DOF joint ``j``
    belongs to, or None when joint ``j`` is not part of an S."""
    k = 1
    for letter in joints:
        width = len(JOINT_LETTERS.get(letter, ("R",)))
        if letter == "S" and k <= j < k + width:
            return k, k + width - 1
        k += width
    return None


def implied_conditions(joints: str) -> tuple:
    """The conditions a joint string implies by itself (U: ``w_j ⊥ w_{j+1}``;
    S: ``w_j ⊥ w_{j+1}``, ``w_{j+1} ⊥ w_{j+2}``), sorted."""
    expand_joints(joints)
    out, j = set(), 1
    for letter in joints:
        if letter == "U":
            out.add(Condition(j, j + 1, "perp"))
        elif letter == "S":
            out |= {Condition(j, j + 1, "perp"), Condition(j + 1, j + 2, "perp")}
        j += len(JOINT_LETTERS[letter])
    return tuple(sorted(out))


def expand_joints(joints: str, max_joints: int = MAX_JOINTS) -> tuple[str, ...]:
    """Expand a joint string into 1-DOF joints: ``"UPS" -> R R P R R R`` (at most
    ``max_joints``: :data:`MAX_JOINTS` for a limb, :data:`MAX_SERIAL_JOINTS` for a serial robot)."""
    if not isinstance(joints, str) or not joints:
        raise SpecError(f"joints must be a non-empty string of R, P, U, S, got {joints!r}")
    if len(joints) > max_joints:  # more letters than joints allowed: no need to look further
        shown = repr(joints) if len(joints) <= 20 else repr(joints[:20]) + "..."
        what = "serial robot" if max_joints > MAX_JOINTS else "limb"
        raise SpecError(
            f"{what} {shown} has {len(joints)} letters, so at least {len(joints)} one-DOF joints; "
            f"at most {max_joints} are allowed"
        )
    kinds: list[str] = []
    for pos, letter in enumerate(joints, 1):
        if letter not in JOINT_LETTERS:
            raise SpecError(f"unknown joint letter {letter!r} at position {pos} in {joints!r} (use R, P, U, S)")
        kinds += JOINT_LETTERS[letter]
    if len(kinds) > max_joints:
        what = "serial robot" if max_joints > MAX_JOINTS else "limb"
        raise SpecError(f"{what} {joints!r} has {len(kinds)} one-DOF joints; at most {max_joints} are allowed")
    return tuple(kinds)


def exact_number(value, name: str) -> sp.Rational:
    """The exact rational a nominal value stands for.

    Integers are exact; a float is taken by its shortest decimal representation
    (``repr``: ``0.1`` is ``1/10``, ``1e-35`` is ``10**-35``, ``0.333333333333333``
    is ``333333333333333/10**15``), never rounded to a "nicer" number.  Specs read
    TOML floats as ``Decimal`` (:mod:`symcal.model.specs`), so a value is the decimal
    exactly as written, even with more digits than a double holds.
    ``Fraction``, ``Decimal`` and sympy rationals are exact already.

    Raises
    ------
    SpecError
        For anything that is not a finite real number.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float, Fraction, Decimal, sp.Rational)):
        raise SpecError(f"nominal {name} must be a number, got {value!r}")
    if isinstance(value, sp.Rational):
        return value
    if isinstance(value, int):
        return sp.Integer(value)
    if isinstance(value, Fraction):
        return sp.Rational(value.numerator, value.denominator)
    if isinstance(value, float) and not math.isfinite(value):
        raise SpecError(f"nominal {name} must be finite, got {value!r}")
    if isinstance(value, Decimal) and not value.is_finite():
        raise SpecError(f"nominal {name} must be finite, got {value!r}")
    return sp.Rational(repr(value) if isinstance(value, float) else str(value))


def _quarter_turns(value, name: str) -> sp.Expr:
    """Exact angle in radians from a value in degrees (multiples of 90° only)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, Fraction, Decimal, sp.Rational)):
        raise SpecError(f"nominal {name} must be a number of degrees, got {value!r}")
    deg = exact_number(value, name)
    if deg % 90 != 0:
        raise SpecError(
            f"nominal {name} = {value} deg: fixed angles must be multiples of 90 deg so that identities stay exact "
            f"(the value is taken exactly as written); leave a generic angle out (it stays symbolic)"
        )
    turns = int((deg / 90) % 4)
    return (sp.Integer(0), sp.pi / 2, sp.pi, -sp.pi / 2)[turns]


def _length(value, name: str) -> sp.Rational:
    return exact_number(value, name)


@dataclass(frozen=True)
class Limb:
    """An immutable limb definition with its resolved nominal geometry.

    Build it with :meth:`Limb.define` or :func:`~symcal.model.catalog.catalog_limb`.

    Attributes
    ----------
    joints : str
        The joint letters as written, e.g. ``"UPS"``.
    kinds : tuple of str
        The expanded 1-DOF joints ``'R'``/``'P'``, joint ``j`` at index ``j-1``.
    actuated : int or None
        1-based index of the actuated joint in the expanded chain.
    conditions : tuple of Condition
        All conditions (written and implied by U/S), sorted.
    fixed : dict
        Nominal values fixed by conditions, joint types or the definition,
        by nominal name (``alpha1``, ``a2`` ...).
    fixed_by : dict
        For each fixed value, what fixed it (provenance: not part of equality).
    origin : str
        Where the definition came from, for messages (e.g. ``"robot.toml:
        limbs[2]"``); empty for the catalog and the API.  Not part of equality.
    notes : tuple of str
        Remarks about the definition that a report should show (e.g. that the
        nominal coincidences differ from a catalog limb's).  Not part of equality.
    """

    joints: str
    kinds: tuple
    actuated: int | None
    conditions: tuple
    fixed_items: tuple
    fixed_by_items: tuple = field(compare=False)
    name: str = field(default="", compare=False)
    origin: str = field(default="", compare=False)
    notes: tuple = field(default=(), compare=False)
    #: Conditions the mechanism's closure holds, not the free limb (spec key ``held``):
    #: they hold on a variety of the joint variables (:mod:`symcal.derive.variety`).
    held: tuple = ()
    #: The platform motion the mechanism imposes on this limb's end frame
    #: (``""``, ``"translational"`` or ``"planar"``; spec key ``motion``).
    motion: str = ""

    # -- construction ---------------------------------------------------------------
    @classmethod
    def define(
        cls,
        joints: str,
        actuated: int | None = None,
        conditions: Iterable[str | Condition] = (),
        nominal: Mapping[str, object] | None = None,
        name: str | None = None,
        *,
        serial: bool = False,
        nominal_by: Mapping[str, str] | None = None,
        origin: str = "",
        notes: Iterable[str] = (),
        held: Iterable[str | Condition] = (),
        motion: str = "",
    ) -> "Limb":
        """Define a limb and resolve its nominal geometry.

        Parameters
        ----------
        joints
            Joint string of ``R``, ``P``, ``U``, ``S`` (at most six 1-DOF joints).
        actuated
            1-based index of the actuated joint in the expanded chain, or None.
        conditions
            Conditions between axis directions, e.g. ``["w1 perp w2", "w2 = w3"]``.
        nominal
            Fixed nominal values by the paper's names: lengths ``a_j``, ``d_j``
            and angles ``alpha_j``, ``theta_j`` in degrees (multiples of 90°).
            Every number is taken exactly (:func:`exact_number`).
        nominal_by
            What fixed each nominal value (default ``"given"``), e.g. a
            catalog's coincidence; reported as ``fixed_by``.
        origin, notes
            See the class attributes.
        held
            Conditions held by the mechanism's closure (e.g. ``["w1 = w5"]`` in
            Tsai's 3-UPU): not imposed on the free limb, they define the variety
            of joint values on which the exact tests run (:mod:`symcal.derive.variety`).
        motion
            ``"translational"`` (the end frame's orientation is constant) or
            ``"planar"``, as the mechanism imposes it; ``""`` for none.
        serial
            A serial robot's chain: up to :data:`MAX_SERIAL_JOINTS` joints (a limb
            of a mechanism has at most :data:`MAX_JOINTS`).

        Raises
        ------
        SpecError, ContradictionError
            On malformed input or contradictory conditions.
        """
        kinds = expand_joints(joints, MAX_SERIAL_JOINTS if serial else MAX_JOINTS)
        n = len(kinds)
        if actuated is not None:
            _check_actuated(joints, n, actuated)
        conds = _given_conditions(joints, n, conditions)
        held_conds = _held_conditions(joints, n, held, conds)
        if motion not in ("", "translational", "planar"):
            raise SpecError(f"motion must be 'translational' or 'planar', got {motion!r}")
        if serial and (held_conds or motion):
            raise SpecError("a serial robot has no closure: held conditions and motion apply to limbs of a mechanism")
        fixed: dict[str, sp.Expr] = {}
        fixed_by: dict[str, str] = {}
        fix = _Fixer(fixed, fixed_by)
        _joint_type_implications(joints, conds, fix)
        given = _fix_nominal(joints, kinds, nominal or {}, nominal_by or {}, fix)
        _fix_adjacent_alphas(conds, given, fixed, fix)
        # non-adjacent conditions: solve for the free constant angles in between
        far = [c for c in sorted(conds) if c.k > c.i + 1]
        if far:
            _solve_far_conditions(kinds, far, fixed, fixed_by)

        order = {p.nominal_name: p.sort_key for p in _nominal_parameters(n)}
        fixed_items = tuple(sorted(fixed.items(), key=lambda kv: order[kv[0]]))
        fixed_by_items = tuple((k, fixed_by[k]) for k, _ in fixed_items)
        return cls(joints=joints, kinds=kinds, actuated=actuated, conditions=tuple(sorted(conds)),
                   fixed_items=fixed_items, fixed_by_items=fixed_by_items, name=name or joints, origin=origin,
                   notes=tuple(notes), held=tuple(sorted(held_conds)), motion=motion)

    def renamed(self, name: str) -> "Limb":
        return Limb(self.joints, self.kinds, self.actuated, self.conditions, self.fixed_items, self.fixed_by_items, name,
                    self.origin, self.notes, self.held, self.motion)

    def with_motion(self, motion: str) -> "Limb":
        """The same limb with the platform motion ``motion`` imposed by its mechanism."""
        if motion not in ("", "translational", "planar"):
            raise SpecError(f"motion must be 'translational' or 'planar', got {motion!r}")
        return Limb(self.joints, self.kinds, self.actuated, self.conditions, self.fixed_items, self.fixed_by_items,
                    self.name, self.origin, self.notes, self.held, motion)

    @property
    def has_variety(self) -> bool:
        """Do the exact tests run on a variety of the joint variables (held
        conditions, or a translational platform) rather than on the free limb?"""
        return bool(self.held) or self.motion == "translational"

    # -- derived facts ---------------------------------------------------------------------
    @property
    def n(self) -> int:
        return len(self.kinds)

    @property
    def n_r(self) -> int:
        return self.kinds.count("R")

    @property
    def n_p(self) -> int:
        return self.kinds.count("P")

    @property
    def passive(self) -> tuple[int, ...]:
        """1-based indices of the passive joints."""
        return tuple(j for j in range(1, self.n + 1) if j != self.actuated)

    @cached_property
    def fixed(self) -> dict:
        return dict(self.fixed_items)

    @cached_property
    def fixed_by(self) -> dict:
        return dict(self.fixed_by_items)

    def joint_variable(self, j: int) -> Parameter:
        """The parameter that is joint ``j``'s variable (θ_j or d_j)."""
        return Parameter("theta" if self.kinds[j - 1] == "R" else "d", j)

    def is_joint_variable(self, p: Parameter) -> bool:
        return 1 <= p.index <= self.n and p == self.joint_variable(p.index)

    def nominal_value(self, p: Parameter):
        """Fixed nominal value (sympy), ``None`` if symbolic, or the string
        ``"joint"`` for a joint variable.  β is always 0."""
        if p.kind == "beta":
            return sp.Integer(0)
        if self.is_joint_variable(p):
            return "joint"
        return self.fixed.get(p.nominal_name)

    @property
    def free_nominal(self) -> tuple[str, ...]:
        """Nominal dimensions that stay symbolic, in parameter order."""
        return tuple(
            p.nominal_name
            for p in _nominal_parameters(self.n)
            if p.kind != "beta" and not self.is_joint_variable(p) and p.nominal_name not in self.fixed
        )

    def parallel(self, k: int) -> bool:
        """Are axes ``z_k`` and ``z_{k+1}`` parallel (nominal α_k ∈ {0, π})?"""
        v = self.fixed.get(f"alpha{k}")
        return v is not None and sp.sin(v) == 0

    @property
    def key(self) -> tuple:
        """Identity of the definition (name excluded): identical limbs share derivations."""
        base = (self.kinds, self.actuated, self.conditions, self.fixed_items)
        return base + (self.held, self.motion) if (self.held or self.motion) else base

    def describe(self) -> str:
        act = f", actuated joint {self.actuated}" if self.actuated else ", passive"
        return f"{self.name}: {self.joints} ({self.n} joints{act})"


# -- the steps of Limb.define ---------------------------------------------------------------

def _check_actuated(joints: str, n: int, actuated) -> None:
    if isinstance(actuated, bool) or not isinstance(actuated, int):
        raise SpecError(f"actuated must be a joint index (integer), got {actuated!r}")
    if not 1 <= actuated <= n:
        raise SpecError(f"actuated joint {actuated} is out of range 1..{n} for {joints!r}")
    inside = spherical_joint_of(joints, actuated)
    if inside is not None:
        raise SpecError(
            f"actuated joint {actuated} is one of the axes {inside[0]}-{inside[1]} of the S joint of {joints!r}; "
            f"a spherical joint is passive: actuate an R, P or U axis"
        )


def _given_conditions(joints: str, n: int, conditions) -> dict:
    """The written conditions, ``{Condition: "given"}`` in the order given."""
    conds: dict[Condition, str] = {}
    for c in conditions:
        cond = c if isinstance(c, Condition) else Condition.parse(c)
        if cond.k > n + 1:
            raise SpecError(
                f"condition '{cond.ascii}' refers to w{cond.k}, but {joints!r} has axes w0..w{n + 1} only"
            )
        conds.setdefault(cond, "given")
    return conds


def _held_conditions(joints: str, n: int, held, conds: dict) -> list:
    held_conds: list[Condition] = []
    for c in held:
        cond = c if isinstance(c, Condition) else Condition.parse(c)
        if cond.k > n + 1:
            raise SpecError(f"held condition '{cond.ascii}' refers to w{cond.k}, but {joints!r} has axes w0..w{n + 1} only")
        if cond in conds:
            raise SpecError(f"held condition '{cond.ascii}' is also a condition of the limb; give it once")
        if cond.k == cond.i + 1:
            raise SpecError(
                f"held condition '{cond.ascii}' relates adjacent axes, whose angle no joint changes; "
                f"make it a condition of the limb"
            )
        if cond not in held_conds:
            held_conds.append(cond)
    return held_conds


class _Fixer:
    """``fix(name, value, why)``: record a nominal value and what fixed it; a second,
    different value for the same name is a contradiction."""

    def __init__(self, fixed: dict, fixed_by: dict):
        self.fixed, self.fixed_by = fixed, fixed_by

    def __call__(self, pname: str, value, why: str) -> None:
        fixed, fixed_by = self.fixed, self.fixed_by
        if pname in fixed and sp.simplify(fixed[pname] - value) != 0:
            raise ContradictionError(
                f"{pname} = {show_value(value)} ({why}) contradicts {pname} = {show_value(fixed[pname])} ({fixed_by[pname]})"
            )
        if pname not in fixed:
            fixed[pname], fixed_by[pname] = value, why


def _joint_type_implications(joints: str, conds: dict, fix: _Fixer) -> None:
    """U and S joints: orthogonal, intersecting / concurrent axes."""
    j = 1
    for letter in joints:
        if letter == "U":
            conds.setdefault(Condition(j, j + 1, "perp"), "U joint")
            fix(f"a{j}", sp.Integer(0), f"U joint {j}-{j + 1}: axes intersect")
        elif letter == "S":
            conds.setdefault(Condition(j, j + 1, "perp"), "S joint")
            conds.setdefault(Condition(j + 1, j + 2, "perp"), "S joint")
            fix(f"a{j}", sp.Integer(0), f"S joint {j}-{j + 2}: axes concurrent")
            fix(f"a{j + 1}", sp.Integer(0), f"S joint {j}-{j + 2}: axes concurrent")
            fix(f"d{j + 1}", sp.Integer(0), f"S joint {j}-{j + 2}: axes concurrent")
        j += len(JOINT_LETTERS[letter])


def _fix_nominal(joints: str, kinds: tuple, nominal: Mapping, nominal_by: Mapping, fix: _Fixer) -> set:
    """The user's / catalog's nominal values; returns the names given."""
    n = len(kinds)
    given: set[str] = set()
    for key, value in nominal.items():
        if not isinstance(key, str):
            raise SpecError(f"nominal keys must be names like 'a1', got {key!r}")
        p = Parameter.parse_nominal(key)
        top = n + 1 if p.kind in ("theta", "d") else n
        if p.index > top:
            raise SpecError(f"nominal {key}: index out of range 0..{top} for {joints!r}")
        if 1 <= p.index <= n and (
            (p.kind == "theta" and kinds[p.index - 1] == "R") or (p.kind == "d" and kinds[p.index - 1] == "P")
        ):
            raise SpecError(f"nominal {key} is the variable of joint {p.index} ({kinds[p.index - 1]}); it cannot be fixed")
        if p.kind == "beta":
            if _length(value, key) != 0:
                raise SpecError(f"nominal {key} must be 0: Hayati's beta is zero nominally (Eq. 1)")
            continue
        v = _quarter_turns(value, key) if p.kind in ("alpha", "theta") else _length(value, key)
        fix(key, v, nominal_by.get(key, "given"))
        given.add(key)
    return given


def _fix_adjacent_alphas(conds: dict, given: set, fixed: dict, fix: _Fixer) -> None:
    """Adjacent direction conditions fix alpha (a given alpha must agree)."""
    by_alpha: dict[int, Condition] = {}
    for cond in sorted(conds):
        if cond.k == cond.i + 1:
            v = sp.pi / 2 if cond.kind == "perp" else sp.Integer(0)
            if cond.i in by_alpha and by_alpha[cond.i].kind != cond.kind:
                raise ContradictionError(f"conditions '{by_alpha[cond.i]}' and '{cond}' contradict each other")
            by_alpha[cond.i] = cond
            if f"alpha{cond.i}" in given:
                ok = sp.cos(fixed[f"alpha{cond.i}"]) == 0 if cond.kind == "perp" else sp.cos(fixed[f"alpha{cond.i}"]) == 1
                if not ok:
                    raise ContradictionError(
                        f"nominal alpha{cond.i} = {show_value(fixed[f'alpha{cond.i}'])} contradicts '{cond}'"
                    )
                continue
            fix(f"alpha{cond.i}", v, str(cond))


def _nominal_parameters(n: int) -> list[Parameter]:
    ps = [Parameter(k, j) for j in range(n + 1) for k in KINDS]
    return ps + [Parameter("theta", n + 1), Parameter("d", n + 1)]


def show_value(v) -> str:
    """A nominal value as people read it: angles in degrees (``90 deg``), lengths as numbers."""
    if isinstance(v, sp.Expr) and v.has(sp.pi):
        return f"{sp.simplify(v * 180 / sp.pi)} deg"
    return str(v)


_CANDIDATES = (sp.Integer(0), sp.pi / 2, sp.pi, -sp.pi / 2)


def _direction_dot(kinds, i: int, k: int, values: Mapping[str, sp.Expr]):
    """w_i · w_k as an exact polynomial in the joint angles between i and k.

    w_k in K_i is ``Rx(α_i) Rz(θ_{i+1}) Rx(α_{i+1}) ... Rz(θ_{k-1}) Rx(α_{k-1}) e_z``;
    θ_m is a joint variable for a revolute joint m, otherwise a constant."""
    n = len(kinds)
    var_angles = [f"q{m}" for m in range(i + 1, k) if 1 <= m <= n and kinds[m - 1] == "R"]
    R = TrigRing(angles=var_angles, lengths=[])

    def cs(name):
        v = values[name]
        return R.const(sp.cos(v)), R.const(sp.sin(v))

    def rx(c, s):
        return [[R.one, R.zero, R.zero], [R.zero, c, -s], [R.zero, s, c]]

    def rz(c, s):
        return [[c, -s, R.zero], [s, c, R.zero], [R.zero, R.zero, R.one]]

    M = rx(*cs(f"alpha{i}"))
    for m in range(i + 1, k):
        if 1 <= m <= n and kinds[m - 1] == "R":
            M = R.matmul(M, rz(R.cos(f"q{m}"), R.sin(f"q{m}")))
        else:
            M = R.matmul(M, rz(*cs(f"theta{m}")))
        M = R.matmul(M, rx(*cs(f"alpha{m}")))
    return R, R.reduce(M[2][2])


def _solve_far_conditions(kinds, far: list[Condition], fixed: dict, fixed_by: dict) -> None:
    """Fix the free constant angles between non-adjacent axes so that every
    non-adjacent condition holds at every configuration (exact check over the
    candidates 0, 90, 180, -90 degrees)."""
    n = len(kinds)
    unknown: list[str] = []
    for c in far:
        names = [f"alpha{m}" for m in range(c.i, c.k)]
        names += [f"theta{m}" for m in range(c.i + 1, c.k) if not (1 <= m <= n and kinds[m - 1] == "R")]
        for nm in names:
            if nm not in fixed and nm not in unknown:
                unknown.append(nm)
    if len(unknown) > 6:
        raise SpecError(f"too many free angles ({len(unknown)}) to resolve conditions {', '.join(map(str, far))}")
    failures: dict[Condition, str] = {}
    for combo in itertools.product(_CANDIDATES, repeat=len(unknown)):
        values = dict(fixed)
        values.update(zip(unknown, combo))
        ok = True
        for c in far:
            R, dot = _direction_dot(kinds, c.i, c.k, values)
            target = R.zero if c.kind == "perp" else R.one
            if R.reduce(dot - target) != 0:
                ok = False
                if dot.is_ground or not unknown:
                    failures[c] = "contradicts" if dot.is_ground else "varies"
                else:
                    failures.setdefault(c, "varies" if not dot.is_ground else "contradicts")
                break
        if ok:
            for nm, v in zip(unknown, combo):
                fixed[nm] = v
                fixed_by[nm] = "solved for " + ", ".join(f"'{c}'" for c in far)
            return
    c = far[0] if not failures else next(iter(failures))
    between = [m for m in range(c.i + 1, c.k) if 1 <= m <= n and kinds[m - 1] == "R"]
    if between:
        raise ContradictionError(
            f"condition '{c}' cannot hold at every configuration: revolute joint(s) "
            f"{', '.join(map(str, between))} turn(s) w{c.k} relative to w{c.i}"
        )
    raise ContradictionError(f"condition '{c}' contradicts the other conditions")
