"""The twist kernels of a generated mechanism module: closed-form twists of a numeric limb (sympy),
their CSE and printing into the record the templates render (:class:`Kernel`, :class:`NumbaKernel`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy as sp
from sympy.printing.numpy import NumPyPrinter

from symcal.errors import SpecError
from symcal.derive.frames import joint_symbol, link_transforms, mdh_transform, rot_z, trans
from symcal.numeric.instance import Instance
from symcal.model.parameters import KINDS, Parameter, unit_twist
from symcal.emit.literals import _identifier


#: Names the kernel functions use themselves (CSE and joint symbols must not clash).
_KERNEL_LOCALS = frozenset({"np", "cos", "sin", "batch", "joints", "passive", "errors", "values"})


# ---------------------------------------------------------------------------------------
# Derivation: closed-form twists of a numeric limb (pure sympy)
# ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class LimbTwists:
    """Closed-form twists of one limb of a numeric instance, about the limb's end point.

    The reference point is the origin ``A_{n+2}`` of the limb's end frame, which is
    the platform reference point ``P`` at every closed configuration; twists are
    ``(linear; angular)`` in base coordinates (:mod:`symcal.model.screws`).

    Attributes
    ----------
    joints : tuple of sympy.Symbol
        ``q_1 .. q_n``, the only free symbols of the expressions.
    passive : sympy.Matrix, shape (6, #passive)
        Unit twists of the passive joints, in joint order.
    errors : sympy.Matrix, shape (6, len(parameters))
        Unit error twists of Eq. (2) of ``parameters``.
    parameters : tuple of Parameter
    nominal : tuple of sympy.Symbol
        Nominal dimensions left symbolic (:func:`local_limb_twists`; empty for
        :func:`limb_twists`, whose nominal values are substituted).
    """

    joints: tuple
    passive: sp.Matrix
    errors: sp.Matrix
    parameters: tuple
    nominal: tuple = ()


def _numeric_nominal(li) -> dict:
    """Substitution of the limb's free nominal symbols by the instance's floats
    (fixed values stay exact, so exact zeros stay zero)."""
    return {sp.Symbol(name, real=True): sp.Float(li.nominal[name]) for name in li.limb.free_nominal}


def _frames(li) -> list:
    """Poses of ``K_0 .. K_{n+2}`` in the base frame (Eq. 1 with the numeric nominal
    values and the mounting ``M_i``), sympy 4×4 matrices in ``q_1..q_n``."""
    sub = _numeric_nominal(li)
    F = [sp.Matrix(4, 4, [sp.Float(float(x)) for x in np.asarray(li.base, dtype=float).flat])]
    for A in link_transforms(li.limb):
        F.append(F[-1] * A.xreplace(sub))
    return F


def _twists_from_frames(li, F, params, nominal=()) -> LimbTwists:
    c = F[-1][:3, 3]

    def origin(k):
        return F[k][:3, 3]

    def axis(k, col):
        return F[k][:3, col]

    def line(r, s):
        return (r - c).cross(s).col_join(s)

    def free(s):
        return s.col_join(sp.zeros(3, 1))

    passive = [line(origin(j), axis(j, 2)) if li.limb.kinds[j - 1] == "R" else free(axis(j, 2)) for j in li.passive]
    errors = [unit_twist(p, origin, axis, line, free) for p in params]
    return LimbTwists(
        joints=tuple(joint_symbol(j) for j in range(1, li.n + 1)),
        passive=sp.Matrix.hstack(*passive) if passive else sp.zeros(6, 0),
        errors=sp.Matrix.hstack(*errors) if errors else sp.zeros(6, 0),
        parameters=params,
        nominal=tuple(nominal),
    )


def _check_limb(instance, i):
    if isinstance(i, bool) or not isinstance(i, int) or not 0 <= i < len(instance.limbs):
        raise SpecError(f"limb index must be an integer 0..{len(instance.limbs) - 1}, got {i!r}")
    return instance.limbs[i]


def limb_twists(instance: Instance, i: int, parameters) -> LimbTwists:
    """Passive joint twists and unit error twists (Eq. 2) of limb ``i`` in closed form.

    Parameters
    ----------
    instance : Instance
        Numeric instance (:func:`~symcal.numeric.build.build_instance`); its nominal
        values and mounting transform are substituted as floats.
    i : int
        Limb index (0-based).
    parameters : sequence of Parameter or str
        Columns of ``errors``, e.g. ``TrueRank.limbs[i].minimal``.

    Returns
    -------
    LimbTwists
        Expressions in the joint values only: ``θ_j`` line(A_j, z_j), ``d_j``
        free(z_j), ``a_j`` free(x_{j+1}), ``α_j`` line(A_{j+1}, x_{j+1}), ``β_j``
        line(A_{j+1}, y_{j+1}); a line twist is ``((r − c) × s; s)`` and a free one
        ``(s; 0)`` about the end point ``c = A_{n+2}``.
    """
    li = _check_limb(instance, i)
    params = tuple(Parameter.parse(p) if isinstance(p, str) else p for p in parameters)
    return _twists_from_frames(li, _frames(li), params)


def structural_values(li) -> dict:
    """The fixed nominal values of a limb instance that its kernels keep exact: every
    value the limb type fixes (``Limb.fixed``, β = 0) whose float in the instance is
    exactly the float of the exact value; name -> sympy number."""
    out = {}
    for j in range(li.n + 2):
        for kind in KINDS if j <= li.n else ("theta", "d"):
            p = Parameter(kind, j)
            if li.limb.is_joint_variable(p):
                continue
            exact = li.limb.nominal_value(p)
            if exact is not None and float(exact) == float(li.nominal[p.nominal_name]):
                out[p.nominal_name] = exact
    return out


def local_limb_twists(instance: Instance, i: int, parameters) -> LimbTwists:
    """Like :func:`limb_twists`, but in the coordinates of the limb's base frame
    ``K_0`` and symbolic in its nominal dimensions.

    The values the limb type fixes (:func:`structural_values`) stay exact, so
    exact zeros stay zero; every other non-joint parameter of Eq. (1) is a sympy
    symbol named after it (``d0``, ``alpha2`` ...), listed in ``nominal``.  The
    twists in base coordinates are ``blockdiag(R, R)`` times these, ``R`` the
    rotation of the mounting ``K_0`` (both the axis points and the end point move
    with the mounting).  A generated module binds the symbols from its ``NOMINAL``.
    """
    li = _check_limb(instance, i)
    params = tuple(Parameter.parse(p) if isinstance(p, str) else p for p in parameters)
    fixed = structural_values(li)
    symbols = []

    def value(kind, j):
        p = Parameter(kind, j)
        if li.limb.is_joint_variable(p):
            return joint_symbol(j)
        if p.nominal_name in fixed:
            return fixed[p.nominal_name]
        sym = sp.Symbol(p.nominal_name, real=True)
        symbols.append(sym)
        return sym

    F = [sp.eye(4)]
    for j in range(li.n + 1):
        F.append(F[-1] * mdh_transform(*(value(kind, j) for kind in KINDS)))
    F.append(F[-1] * rot_z(value("theta", li.n + 1)) * trans(z=value("d", li.n + 1)))
    return _twists_from_frames(li, F, params, symbols)


# ---------------------------------------------------------------------------------------
# Emission record
# ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Term:
    """One common subexpression ``name = expr`` of a kernel (``expr``: printer output)."""

    name: str
    expr: str


@dataclass(frozen=True)
class Entry:
    """One structurally nonzero output entry ``out[:, row, column] = expr``."""

    row: int
    column: int
    expr: str


@dataclass(frozen=True)
class Input:
    """A joint value the kernel reads: ``name = joints[:, column]``."""

    name: str
    column: int


@dataclass(frozen=True)
class NominalInput:
    """A nominal dimension the kernel reads: ``name = values[name]`` (``values`` the
    limb's ``NOMINAL["Lk"]["parameters"]``, bound at import)."""

    name: str


@dataclass(frozen=True)
class Kernel:
    """The twist kernel of one limb.

    Attributes
    ----------
    name : str
        Function name in the generated module.
    limb : int
        1-based limb number.
    inputs : tuple of Input
        Joint values used (those the expressions depend on).
    nominal : tuple of NominalInput
        Nominal dimensions used (read from ``NOMINAL``).
    terms : tuple of Term
        CSE assignments in evaluation order (empty without CSE).
    passive, errors : tuple of Entry
        Nonzero entries of the passive joint twists ``(B, 6, n_passive)`` and of
        the error twists ``(B, 6, n_errors)``.
    ops : int
        ``sympy.count_ops`` of the emitted code (terms and outputs).
    ops_unsimplified : int
        ``sympy.count_ops`` of the expressions before CSE.
    constants : tuple of str
        Names of the terms that depend on nominal dimensions only (no joint value):
        the numba backend evaluates them once per call, not per configuration.
    numba : NumbaKernel
        The same kernel as the numba backend's scalar code reads it (ready strings).
    """

    name: str
    limb: int
    inputs: tuple
    nominal: tuple
    terms: tuple
    passive: tuple
    errors: tuple
    n_passive: int
    n_errors: int
    ops: int
    ops_unsimplified: int
    constants: tuple = ()
    numba: "NumbaKernel | None" = None


@dataclass(frozen=True)
class NumbaKernel:
    """A kernel as ``module_numba.py.jinja`` writes it, per configuration lane ``l``.

    Attributes
    ----------
    constant_nominal : tuple of (str, int)
        Nominal dimensions (name, index in ``Kernel.nominal``) the constant terms read.
    nominal, constants, inputs : tuple of (str, int)
        Nominal dimensions, constant terms (index in ``Kernel.constants``) and joint values
        (index in ``Kernel.inputs``) the per-configuration code reads (only those it uses).
    trig : tuple of int
        Indices of the inputs whose cos and sin come from ``_nb_sincos``.
    terms : tuple of (str, str)
        The non-constant terms: name and the Python source of its value (printed sympy, or
        ``trig[...]`` for a term that is the cos or sin of a joint value).
    """

    constant_nominal: tuple
    nominal: tuple
    constants: tuple
    inputs: tuple
    trig: tuple
    terms: tuple


def _numba_kernel(inputs, nominal, replacements, reduced, constant, terms) -> NumbaKernel:
    """The :class:`NumbaKernel` of a kernel: ``inputs`` / ``nominal`` the (record, symbol)
    pairs read, ``replacements`` and ``reduced`` the CSE, ``constant`` the constant symbols,
    ``terms`` the printed terms (in the order of ``replacements``)."""
    position = {symbol: k for k, (_, symbol) in enumerate(inputs)}
    const_used, lane_used, trig, lane_terms = set(), set(), set(), []
    for (symbol, e), term in zip(replacements, terms):
        if symbol in constant:
            const_used |= e.free_symbols
        elif isinstance(e, (sp.cos, sp.sin)) and e.args[0] in position:
            k = position[e.args[0]]
            trig.add(k)
            lane_terms.append((term.name, f"trig[{2 * k + isinstance(e, sp.sin)} * _NB_LANES + l]"))
        else:
            lane_used |= e.free_symbols
            lane_terms.append((term.name, term.expr))
    for e in reduced:
        lane_used |= e.free_symbols
    names = [symbol for symbol, _ in replacements if symbol in constant]
    return NumbaKernel(
        constant_nominal=tuple((x.name, k) for k, (x, s) in enumerate(nominal) if s in const_used),
        nominal=tuple((x.name, k) for k, (x, s) in enumerate(nominal) if s in lane_used),
        constants=tuple((s.name, k) for k, s in enumerate(names) if s in lane_used),
        inputs=tuple((x.name, k) for k, (x, s) in enumerate(inputs) if s in lane_used),
        trig=tuple(sorted(trig)),
        terms=tuple(lane_terms),
    )


class _KernelPrinter(NumPyPrinter):
    """numpy printer with bare function names (imported ``from numpy``) and floats
    written with ``repr`` (round-trip exact, platform independent)."""

    def __init__(self):
        super().__init__({"fully_qualified_modules": False})

    def _print_Float(self, expr):
        return repr(float(expr))




def _entries(M: sp.Matrix, printed: dict) -> tuple:
    return tuple(
        Entry(r, c, printed[(r, c)]) for c in range(M.shape[1]) for r in range(M.shape[0]) if (r, c) in printed
    )


def _kernel(number: int, twists: LimbTwists, cse: bool, printer: _KernelPrinter) -> Kernel:
    """CSE (optional) and printing of one limb's twists."""
    outputs, keys = [], []
    for which, M in (("passive", twists.passive), ("errors", twists.errors)):
        for c in range(M.shape[1]):
            for r in range(M.shape[0]):
                e = M[r, c]
                if e != 0:
                    outputs.append(e)
                    keys.append((which, r, c))
    ops_raw = int(sp.count_ops(outputs))
    if cse:
        replacements, reduced = sp.cse(outputs, symbols=sp.numbered_symbols("x"), order="canonical")
    else:
        replacements, reduced = [], outputs
    ops = int(sp.count_ops([e for _, e in replacements]) + sp.count_ops(reduced))
    used = set()
    for e in [e for _, e in replacements] + list(reduced):
        used |= e.free_symbols
    inputs = tuple(Input(_identifier(q.name), k) for k, q in enumerate(twists.joints) if q in used)
    nominal = tuple(NominalInput(_identifier(x.name)) for x in twists.nominal if x in used)
    terms = tuple(Term(_identifier(s.name), printer.doprint(e)) for s, e in replacements)
    constant = set(twists.nominal)
    for s, e in replacements:  # evaluation order: a term's operands come before it
        if e.free_symbols <= constant:
            constant.add(s)
    names = [t.name for t in terms] + [x.name for x in inputs] + [x.name for x in nominal]
    if len(set(names)) != len(names) or _KERNEL_LOCALS & set(names):
        raise SpecError(f"kernel {number}: clashing names in generated code")
    printed = {"passive": {}, "errors": {}}
    for (which, r, c), e in zip(keys, reduced):
        printed[which][(r, c)] = printer.doprint(e)
    numba = _numba_kernel(
        [(x, q) for x, q in zip(inputs, (q for q in twists.joints if q in used))],
        [(x, s) for x, s in zip(nominal, (s for s in twists.nominal if s in used))],
        replacements, reduced, constant, terms)
    return Kernel(
        numba=numba,
        name=_identifier(f"_limb{number}_twists"),
        limb=number,
        inputs=inputs,
        nominal=nominal,
        terms=terms,
        passive=_entries(twists.passive, printed["passive"]),
        errors=_entries(twists.errors, printed["errors"]),
        n_passive=twists.passive.shape[1],
        n_errors=twists.errors.shape[1],
        ops=ops,
        ops_unsimplified=ops_raw,
        constants=tuple(t.name for t, (sym, _) in zip(terms, replacements) if sym in constant),
    )
