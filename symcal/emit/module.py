"""Generated Python modules: a mechanism's identification model as standalone numpy code.

:func:`render_module` writes one module (numpy only) for the numeric instance
of a mechanism that :func:`~symcal.rank.true_rank.true_rank` measures at ``seed``:

* ``PARAMETERS`` — the truly minimal identifiable parameters, qualified by limb
  (``"L1.dd2"``: limb 1 of the mechanism, parameter ``δd_2``), the column order
  of everything else;
* ``forward_kinematics(actuated, errors=None)`` — the nonlinear MDH+β model of
  Eq. (1) with parameter deviations, closed by damped Newton with continuation,
  vectorized over blocks of a batch, failures as NaN rows (``return_ok=True``
  adds the mask);
* ``inverse_kinematics(poses, errors=None)`` — closed form for limbs ending in an
  S joint and Gauss–Newton (:mod:`symcal.runtime.subproblems`, embedded verbatim);
* ``identification_matrix(joints)`` — ``ξ = G η`` (Eq. 6–8) per configuration,
  from closed-form kernels printed from sympy.

The pipeline keeps derivation and emission apart.  :func:`local_limb_twists`
derives per limb the unit joint twists and the unit error twists of Eq. (2) as
sympy expressions in the limb's joint values and its nominal dimensions, in the
limb's base frame ``K_0`` (the generated module binds the dimensions and the
mounting from its ``NOMINAL``, so no number of the model is baked into code).
:func:`module_record` runs ``sympy.cse`` on them (or not), prints every expression with a numpy printer that writes floats
with ``repr`` and hands a small typed record (:class:`ModuleRecord`: kernels with
their CSE terms, outputs and op counts) to the template ``module.py.jinja``.
Every piece of user text (mechanism, limb and source names) reaches the output
as a ``repr()`` string literal only; every identifier is checked against
:data:`IDENTIFIER`.  Same input, same bytes.
"""

from __future__ import annotations

import keyword
import re
from dataclasses import dataclass
from importlib import resources

import numpy as np
import sympy as sp
from sympy.printing.numpy import NumPyPrinter

from symcal.errors import SpecError
from symcal.derive.frames import joint_symbol, link_transforms, mdh_transform, rot_z, trans
from symcal.numeric.instance import Instance
from symcal.numeric.kinematics import CLOSED_FORM_PATTERNS, ik_pattern
from symcal.model.mechanisms import Mechanism
from symcal.model.parameters import KINDS, Parameter, all_parameters
from symcal.rank.true_rank import TrueRank, true_rank
from symcal.emit.environment import python_environment, symcal_version

__all__ = [
    "BACKENDS",
    "IDENTIFIER",
    "TEMPLATE",
    "CalibrationData",
    "Entry",
    "Kernel",
    "LimbData",
    "LimbTwists",
    "ModuleRecord",
    "NumbaKernel",
    "Term",
    "limb_twists",
    "local_limb_twists",
    "calibration_data",
    "module_record",
    "render_module",
    "runtime_source",
    "structural_values",
]

#: The template every generated module comes from.
TEMPLATE = "module.py.jinja"
#: The code identification_matrix can be emitted as (``render_module(backend=...)``):
#: ``"numpy"`` (the default) or ``"numba"`` (compiled scalar code, template
#: ``module_numba.py.jinja``; numpy fallback when numba is not importable).
BACKENDS = ("numpy", "numba")
#: The functions of kernel expressions the numba backend compiles (numpy's, on scalars).
NUMBA_FUNCTIONS = frozenset({"cos", "sin", "tan", "sqrt", "exp", "log", "arcsin", "arccos", "arctan", "arctan2"})
#: What an identifier in generated code must look like.
IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
#: Names the kernel functions use themselves (CSE and joint symbols must not clash).
_KERNEL_LOCALS = frozenset({"np", "cos", "sin", "batch", "joints", "passive", "errors", "values"})
_VERSION = re.compile(r"[0-9A-Za-z.+!_-]+")
#: Names the numba kernel functions use themselves (module_numba.py.jinja).
_NUMBA_KERNEL_LOCALS = frozenset({"q", "b", "start", "values", "constants", "passive", "errors", "np", "cos", "sin"})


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

    def error_twist(p: Parameter):
        j = p.index
        if p.kind == "theta":
            return line(origin(j), axis(j, 2))
        if p.kind == "d":
            return free(axis(j, 2))
        if p.kind == "a":
            return free(axis(j + 1, 0))
        return line(origin(j + 1), axis(j + 1, 0 if p.kind == "alpha" else 1))

    passive = [line(origin(j), axis(j, 2)) if li.limb.kinds[j - 1] == "R" else free(axis(j, 2)) for j in li.passive]
    errors = [error_twist(p) for p in params]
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
        Numeric instance (:func:`~symcal.numeric.instance.build_instance`); its nominal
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


@dataclass(frozen=True)
class LimbData:
    """One limb's tables; every ``*_literal`` / literal tuple is Python source (``repr``)."""

    key: str
    name_literal: str
    joints_literal: str
    kinds_literal: str
    n: int
    actuated_literal: str
    actuated: tuple
    passive: tuple
    parameters: tuple  # of (name literal, value literal), Eq. (1) order
    structural: tuple  # of (name literal, value literal): exact in the kernels
    mounting: tuple  # 4 rows of 4 float literals
    home: tuple  # float literals
    ik_pattern_literal: str  # closed-form IK pattern or None
    joint_columns: tuple  # (start, stop) in JOINTS
    parameter_columns: tuple  # (start, stop) in PARAMETERS


@dataclass(frozen=True)
class ModuleRecord:
    """Everything ``module.py.jinja`` needs; literals are ``repr`` output."""

    version: str
    version_literal: str
    template: str
    mechanism_literal: str
    source_literal: str
    seed: int
    cse: bool
    parameters: tuple  # literals
    joints: tuple  # literals
    actuated: tuple  # literals
    actuated_columns: tuple
    passive_columns: tuple
    error_slots: tuple  # (limb, link j, kind index) per parameter
    home_reading: tuple  # float literals
    limbs: tuple
    kernels: tuple
    numpy_functions: tuple
    ops: int
    ops_unsimplified: int
    runtime_source: str  # symcal/runtime/subproblems.py, the whole file
    calibration: "CalibrationData | None" = None  # emit --calibration: the calibrated machine, baked as data
    #: Limbs whose kernels are the same code (copies of a limb type): per group the
    #: 0-based limb indices, the first one's kernel is emitted and evaluated for all.
    groups: tuple = ()
    #: Overconstrained (symcal.rank.overconstrained): more than 6 unit wrenches; the module's
    #: identification matrix is (Wᵀ)⁺ Λ and its forward kinematics the least-squares closure.
    overconstrained: bool = False
    #: Number of unit wrenches of actuation and constraint, Σ (6 − #passive).
    wrench_count: int = 6
    #: Code of identification_matrix (:data:`BACKENDS`): ``"numpy"`` (vectorized over the
    #: batch), or ``"numba"`` (scalar code per configuration, compiled by numba at the
    #: first call; ``module_numba.py.jinja``).
    backend: str = "numpy"
    #: The runtime modules the template embeds verbatim, name -> their code below the marker
    #: line (:func:`runtime_body`): symcal.runtime.closure, square or overconstrained, ...
    runtime: dict = None


@dataclass(frozen=True)
class CalibrationData:
    """A validated ``calibration.json`` as literals for ``module.py.jinja`` (``repr`` output).

    Attributes
    ----------
    spec_literal, spec_hash_literal, source_literal : str
        The calibrated spec's name and hash, and the calibration file (for the preamble).
    position_only : bool
        The calibration had no orientation data (the probe rotation is not identified).
    noise_position, noise_orientation : str
        The stated noise (m, rad; float literals): the weights of ``compensate``.
    errors : tuple of (str, tuple of (str, str))
        Per limb key (``"L1"``) the identified deviations ``(name literal, value literal)``,
        by parameter name (``"dtheta1"``), in the order of Eq. (1).
    slots : tuple of (int, int, int, str, str)
        ``(limb index, link j, kind index, limb key, name literal)`` of every deviation:
        where it is added in the link tables of the generated module.
    measurement_frame, probe : tuple
        4 rows of 4 float literals: the base frame in tracker coordinates, the probe
        in platform coordinates.
    """

    spec_literal: str
    spec_hash_literal: str
    source_literal: str
    position_only: bool
    noise_position: str
    noise_orientation: str
    errors: tuple
    slots: tuple
    measurement_frame: tuple
    probe: tuple


class _KernelPrinter(NumPyPrinter):
    """numpy printer with bare function names (imported ``from numpy``) and floats
    written with ``repr`` (round-trip exact, platform independent)."""

    def __init__(self):
        super().__init__({"fully_qualified_modules": False})

    def _print_Float(self, expr):
        return repr(float(expr))


def _identifier(name: str) -> str:
    if not isinstance(name, str) or not IDENTIFIER.fullmatch(name) or keyword.iskeyword(name):
        raise SpecError(f"not a valid identifier for generated code: {name!r}")
    return name


def python_literal(value) -> str:
    """Python source of a str, None, int or float (``repr``; floats round-trip)."""
    if value is None or isinstance(value, str):
        return repr(value)
    if isinstance(value, (bool, np.bool_)):
        raise SpecError(f"unexpected boolean {value!r} in a generated table")
    if isinstance(value, (int, np.integer)):
        return repr(int(value))
    x = float(value)
    if not np.isfinite(x):
        raise SpecError(f"non-finite number {x!r} in a generated table")
    return repr(x)


def matrix_literal(M) -> tuple:
    return tuple(tuple(python_literal(x) for x in row) for row in np.asarray(M, dtype=float))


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


def _limb_parameters(li) -> tuple:
    """(name, value) literals of every non-joint parameter of Eq. (1), in Eq. (1) order."""
    out = []
    for j in range(li.n + 2):
        for kind in KINDS if j <= li.n else ("theta", "d"):
            p = Parameter(kind, j)
            if li.limb.is_joint_variable(p):
                continue
            out.append((python_literal(p.nominal_name), python_literal(li.nominal[p.nominal_name])))
    return tuple(out)


#: Largest |R R^T - I| and |last row - (0, 0, 0, 1)| of a rigid transform in calibration.json.
RIGID_TOL = 1e-9
#: Largest identified deviation accepted from calibration.json (m or rad): beyond it the
#: MDH+beta model of small deviations is not what was calibrated.
MAX_DEVIATION = 0.5


def rigid_transform(M, where: str) -> np.ndarray:
    try:
        A = np.array(M, dtype=float)
    except (TypeError, ValueError):
        raise SpecError(f"{where}: expected a 4x4 matrix of numbers") from None
    if A.shape != (4, 4):
        raise SpecError(f"{where}: expected a finite 4x4 matrix, got shape {A.shape}")
    if not np.all(np.isfinite(A)):
        raise SpecError(f"{where}: expected a finite 4x4 matrix, got {int(np.sum(~np.isfinite(A)))} entries that are "
                        "not finite")
    R = A[:3, :3]
    off = float(np.max(np.abs(R @ R.T - np.eye(3))))
    bottom = float(np.max(np.abs(A[3] - [0.0, 0.0, 0.0, 1.0])))
    if off > RIGID_TOL or bottom > RIGID_TOL or np.linalg.det(R) <= 0.0:
        raise SpecError(f"{where}: not a rigid transform (|R R^T - I| = {off:.1e}, last row off by {bottom:.1e}, "
                        f"det R = {np.linalg.det(R):.3g})")
    return A


def calibration_header(calibration, where: str) -> tuple:
    """``(spec, position_only, noise)`` of a ``calibration.json`` dict, checked: a JSON
    object of :data:`symcal.calibration.core.CALIBRATION_FORMAT` with ``kind`` absent,
    ``"mechanism"`` or ``"serial"``, ``spec.name`` and ``spec.hash`` strings, a boolean
    ``position_only`` and finite noise values >= 0.
    ``where`` (e.g. ``"file.json: "``) starts every message (one line, :class:`SpecError`)."""
    from symcal.calibration.core import CALIBRATION_FORMAT

    if not isinstance(calibration, dict):
        raise SpecError(f"{where}expected a JSON object (a calibration.json written by symcal calibrate)")
    if calibration.get("format") != CALIBRATION_FORMAT:
        raise SpecError(f"{where}format: not a symcal calibration (expected {CALIBRATION_FORMAT!r}, "
                        f"got {calibration.get('format')!r:.60})")
    kind = calibration.get("kind", "mechanism")
    if kind not in ("mechanism", "serial"):  # null read as 'a calibration of a None robot'
        raise SpecError(f"{where}kind: expected \"serial\" (a serial robot) or no kind (a parallel machine), got "
                        f"{'null' if kind is None else repr(kind)[:40]}")
    spec = calibration.get("spec")
    if not isinstance(spec, dict) or not isinstance(spec.get("name"), str) or not isinstance(spec.get("hash"), str):
        raise SpecError(f"{where}spec: expected {{\"name\": ..., \"hash\": ...}}")
    position_only = calibration.get("position_only")
    if not isinstance(position_only, bool):
        raise SpecError(f"{where}position_only: expected true or false, got {position_only!r:.40}")
    noise = calibration.get("noise")
    if not isinstance(noise, dict):
        raise SpecError(f"{where}noise: expected {{\"position\": m, \"orientation\": rad}}")
    for name in ("position", "orientation"):
        value = noise.get(name)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value < 0:
            raise SpecError(f"{where}noise.{name}: expected a finite number >= 0, got {value!r:.40}")
    return spec, position_only, noise


def calibration_deviations(values: dict, n: int, where: str, owner: str = "") -> list:
    """``[(Parameter, value)]`` of one chain of ``n`` joints, in model order, from a
    ``{"dtheta1": value, ...}`` object: known names, finite values, |value| <=
    :data:`MAX_DEVIATION`.  ``where`` names the object (``"file: errors.L1"``), ``owner``
    starts the joint count in the unknown-name message (``"limb L1 has "``)."""
    allowed = {p.name: p for p in all_parameters(n)}
    out = []
    for name, value in values.items():
        if name not in allowed:
            raise SpecError(f"{where}.{name!s:.40}: unknown parameter ({owner}{n} joints: dtheta0..dd{n + 1})")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
            raise SpecError(f"{where}.{name}: expected a finite number, got {value!r:.40}")
        if abs(value) > MAX_DEVIATION:
            raise SpecError(f"{where}.{name}: {value!r} is not a small deviation (|value| > {MAX_DEVIATION})")
        out.append((allowed[name], float(value)))
    out.sort(key=lambda pv: pv[0].sort_key)
    return out


def calibration_transforms(calibration: dict, where: str) -> dict:
    """``{"measurement_frame": literals, "probe": literals}``: the two rigid 4x4
    transforms of a ``calibration.json`` dict, checked (:func:`rigid_transform`)."""
    out = {}
    for block in ("measurement_frame", "probe"):
        value = calibration.get(block)
        if not isinstance(value, dict) or "matrix" not in value:
            raise SpecError(f"{where}{block}: expected an object with a 4x4 \"matrix\"")
        out[block] = matrix_literal(rigid_transform(value["matrix"], f"{where}{block}.matrix"))
    return out


def calibration_data(calibration, mechanism: Mechanism, instance: Instance, spec_hash: str | None = None,
                     source: str | None = None) -> CalibrationData:
    """Validate a ``calibration.json`` dict against the mechanism and return its literals.

    Parameters
    ----------
    calibration : dict
        The parsed ``calibration.json`` (:meth:`symcal.calibration.core.Calibration.to_json`).
    mechanism : Mechanism
        The mechanism the module is generated for; its name must be the calibrated spec's.
    instance : Instance
        The numeric instance emitted (limb count, joint counts).
    spec_hash : str, optional
        The hash of the spec given to ``emit`` (:func:`symcal.calibration.core.spec_fingerprint`);
        when given it must equal the calibration's ``spec.hash``.
    source : str, optional
        The calibration file's name, prefixed to every error message.

    Raises
    ------
    SpecError
        One line naming the file and the key: not a symcal calibration, another spec
        (name or hash), unknown limb keys or parameter names, non-finite or implausibly
        large deviations (> :data:`MAX_DEVIATION`), a measurement frame or probe that is
        not a rigid 4x4 transform.
    """
    from symcal.calibration.core import calibration_seed

    where = (source or "calibration") + ": "
    spec, position_only, noise = calibration_header(calibration, where)
    if calibration.get("kind", "mechanism") != "mechanism":  # a mechanism's calibration.json has no kind
        raise SpecError(f"{where}kind: a calibration of a {calibration['kind']!s:.20} robot, not of a parallel "
                        "machine; refusing to emit another machine's calibration")
    if spec["name"] != mechanism.name:
        raise SpecError(f"{where}spec.name: the calibration is of {spec['name']!r}, not of {mechanism.name!r}; "
                        f"refusing to emit another machine's calibration")
    if spec_hash is not None and spec["hash"] != spec_hash:
        raise SpecError(f"{where}spec.hash: the spec differs from the one calibrated ({spec['hash']} != {spec_hash}); "
                        f"refusing: recalibrate with this spec or give the calibrated one")
    calibration_seed(calibration, instance.seed, instance.geometry == "random", mechanism.name, where)
    errors = calibration.get("errors")
    if not isinstance(errors, dict):
        raise SpecError(f"{where}errors: expected an object of limbs (\"L1\": {{\"dtheta1\": value, ...}})")
    keys = [f"L{i + 1}" for i in range(len(instance.limbs))]
    unknown = [k for k in errors if k not in keys]
    if unknown:
        raise SpecError(f"{where}errors.{unknown[0]!s:.40}: unknown limb key (expected {keys[0]}..{keys[-1]})")
    literals, slots = [], []
    for i, (key, li) in enumerate(zip(keys, instance.limbs)):
        values = errors.get(key, {})
        if not isinstance(values, dict):
            raise SpecError(f"{where}errors.{key}: expected an object of parameter names to values")
        limb = calibration_deviations(values, li.n, f"{where}errors.{key}", f"limb {key} has ")
        literals.append((key, tuple((python_literal(p.name), python_literal(v)) for p, v in limb)))
        slots += [(i, p.index, KINDS.index(p.kind), key, python_literal(p.name)) for p, _ in limb]
    matrices = calibration_transforms(calibration, where)
    return CalibrationData(
        spec_literal=python_literal(spec["name"]),
        spec_hash_literal=python_literal(spec["hash"]),
        source_literal=python_literal(source),
        position_only=position_only,
        noise_position=python_literal(float(noise["position"])),
        noise_orientation=python_literal(float(noise["orientation"])),
        errors=tuple(literals),
        slots=tuple(slots),
        measurement_frame=matrices["measurement_frame"],
        probe=matrices["probe"],
    )


def module_record(mechanism: Mechanism, seed: int | None = None, cse: bool = True, source: str | None = None,
                  rank=None, calibration=None, spec_hash: str | None = None,
                  calibration_source: str | None = None, backend: str = "numpy") -> ModuleRecord:
    """The typed record of a generated module (see :func:`render_module`).

    ``rank`` may pass a precomputed :func:`~symcal.rank.true_rank.true_rank` result for the
    same mechanism and seed; ``calibration``, ``spec_hash`` and
    ``calibration_source`` go to :func:`calibration_data`.
    """
    if not isinstance(mechanism, Mechanism):
        raise SpecError(f"a generated module needs a Mechanism, got {type(mechanism).__name__}")
    if not isinstance(backend, str) or backend not in BACKENDS:
        raise SpecError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r:.40}")
    if not isinstance(cse, bool):
        raise SpecError(f"cse must be True or False, got {cse!r}")
    if source is not None and not isinstance(source, str):
        raise SpecError(f"source must be a string or None, got {type(source).__name__}")
    spec = calibration.get("spec") if isinstance(calibration, dict) else None
    if isinstance(spec, dict) and spec.get("name") == mechanism.name:  # its seed; another refused before the rank
        from symcal.calibration.core import calibration_seed

        seed = calibration_seed(calibration, seed, mechanism.geometry is None, mechanism.name,
                                (calibration_source or "calibration") + ": ")
    seed = 0 if seed is None else seed
    tr = true_rank(mechanism, seed=seed) if rank is None else rank
    if not isinstance(tr, TrueRank) or not isinstance(tr.instance, Instance):
        raise SpecError(f"rank must be a true_rank result (TrueRank), got {type(tr).__name__}")
    inst = tr.instance
    if inst.seed != seed or len(tr.limbs) != len(inst.limbs):
        raise SpecError("the rank result does not belong to this seed")
    if inst.mechanism is None or tuple(inst.mechanism.limbs) != tuple(mechanism.limbs):
        raise SpecError("the rank result's instance is not an instance of this mechanism")
    version = symcal_version()
    if not _VERSION.fullmatch(version):
        raise SpecError(f"unexpected symcal version string {version!r}")

    printer = _KernelPrinter()
    parameters, joints, actuated, actuated_columns, passive_columns, slots = [], [], [], [], [], []
    limbs, kernels = [], []
    for i, (li, lr) in enumerate(zip(inst.limbs, tr.limbs)):
        number = i + 1
        key = _identifier(f"L{number}")
        params = tuple(Parameter.parse(name) for name in lr.minimal)
        j0, c0 = len(joints), len(parameters)
        for j in range(1, li.n + 1):
            (actuated_columns if j in li.measured else passive_columns).append(len(joints))
            if j in li.measured:
                actuated.append(python_literal(f"{key}.q{j}"))
            joints.append(python_literal(f"{key}.q{j}"))
        for p in params:
            parameters.append(python_literal(f"{key}.{p.name}"))
            slots.append((i, p.index, KINDS.index(p.kind)))
        kernels.append(_kernel(number, local_limb_twists(inst, i, params), cse, printer))
        pattern = ik_pattern(li.limb)
        if pattern is not None and pattern not in CLOSED_FORM_PATTERNS:
            raise SpecError(f"unexpected inverse-kinematics pattern {pattern!r}")
        limbs.append(
            LimbData(
                key=key,
                name_literal=python_literal(li.limb.name),
                joints_literal=python_literal(li.limb.joints),
                kinds_literal=python_literal("".join(li.limb.kinds)),
                n=li.n,
                actuated_literal=repr(tuple(int(j) for j in li.measured)),
                actuated=tuple(li.measured),
                passive=tuple(li.passive),
                parameters=_limb_parameters(li),
                structural=tuple((python_literal(k), python_literal(float(v))) for k, v in structural_values(li).items()),
                mounting=matrix_literal(li.base),
                home=tuple(python_literal(x) for x in li.home),
                ik_pattern_literal=python_literal(pattern),
                joint_columns=(j0, len(joints)),
                parameter_columns=(c0, len(parameters)),
            )
        )
    wrench_count = sum(6 - k.n_passive for k in kernels)
    over = bool(mechanism.overconstrained)
    if (wrench_count <= 6) if over else (wrench_count != 6):
        raise SpecError(f"{mechanism.name!r}: the limbs give {wrench_count} wrenches of actuation and constraint, "
                        f"{'not more than 6 (overconstrained)' if over else 'not 6'}")
    functions = sorted(name for names in printer.module_imports.values() for name in names)
    unsupported = sorted(set(functions) - NUMBA_FUNCTIONS)
    if backend == "numba" and unsupported:
        raise SpecError(f"{mechanism.name!r}: backend numba: the kernels use {', '.join(unsupported)}, "
                        f"which the numba template does not support (emit with the numpy backend)")
    for k in kernels if backend == "numba" else ():
        names = {t.name for t in k.terms} | {x.name for x in k.inputs} | {x.name for x in k.nominal}
        if names & _NUMBA_KERNEL_LOCALS:
            raise SpecError(f"kernel {k.limb}: clashing names in generated numba code")
    home_reading = np.asarray(inst.home_readings, dtype=float).reshape(-1)
    if home_reading.shape != (len(actuated_columns),):
        raise SpecError(f"home_reading: expected {len(actuated_columns)} values, got {home_reading.shape}")
    signatures, groups = {}, []
    for i, k in enumerate(kernels):
        key = (k.inputs, k.nominal, k.terms, k.passive, k.errors, k.n_passive, k.n_errors)
        if key not in signatures:
            signatures[key] = len(groups)
            groups.append([])
        groups[signatures[key]].append(i)
    return ModuleRecord(
        backend=backend,
        overconstrained=over,
        wrench_count=wrench_count,
        groups=tuple(tuple(g) for g in groups),
        version=version,
        version_literal=python_literal(version),
        template=TEMPLATE,
        mechanism_literal=python_literal(mechanism.name),
        source_literal=python_literal(source),
        seed=int(inst.seed),
        cse=cse,
        parameters=tuple(parameters),
        joints=tuple(joints),
        actuated=tuple(actuated),
        actuated_columns=tuple(actuated_columns),
        passive_columns=tuple(passive_columns),
        error_slots=tuple(slots),
        home_reading=tuple(python_literal(x) for x in home_reading),
        limbs=tuple(limbs),
        kernels=tuple(kernels),
        numpy_functions=tuple(_identifier(f) for f in functions),
        ops=sum(k.ops for k in kernels),
        ops_unsimplified=sum(k.ops_unsimplified for k in kernels),
        runtime_source=runtime_source(),
        runtime={name: runtime_body(name) for name in RUNTIME_MODULES},
        calibration=None if calibration is None else calibration_data(
            calibration, mechanism, inst, spec_hash=spec_hash, source=calibration_source),
    )


def runtime_source() -> str:
    """The text of :mod:`symcal.runtime.subproblems` (numpy-only inverse kinematics), which
    every generated module embeds verbatim."""
    return resources.files("symcal.runtime").joinpath("subproblems.py").read_text(encoding="utf-8")


#: The runtime modules (symcal/runtime/NAME.py) a generated mechanism module may embed.
RUNTIME_MODULES = ("closure", "square", "overconstrained", "identification", "pose", "subproblems", "kinematics",
                   "calibrated", "numba_backend", "numba_pose", "numba_pose_rows")
#: The line of a runtime module after which everything is embedded verbatim (above it: the
#: docstring and the imports that name what the generated module binds elsewhere).
EMBED_MARKER = "# --- generated modules embed everything below this line verbatim (symcal.emit.module.runtime_body) ---"


def runtime_body(name: str) -> str:
    """The code of ``symcal/runtime/NAME.py`` below :data:`EMBED_MARKER`, as generated modules embed it."""
    text = resources.files("symcal.runtime").joinpath(f"{name}.py").read_text(encoding="utf-8")
    head, marker, body = text.partition(EMBED_MARKER + "\n")
    if not marker:
        raise RuntimeError(f"symcal/runtime/{name}.py has no embedding marker line")
    return body.strip("\n")


def render_module(mechanism: Mechanism, seed: int | None = None, cse: bool = True, source: str | None = None,
                  rank=None, calibration=None, spec_hash: str | None = None,
                  calibration_source: str | None = None, backend: str = "numpy") -> str:
    """Generate a standalone numpy module of the mechanism's identification model.

    Parameters
    ----------
    mechanism : Mechanism
    seed : int, optional
        Seed of the numeric instance and of the rank measurement
        (:func:`~symcal.rank.true_rank.true_rank`).  Default: the ``calibration``'s seed, else 0.  A
        drawn geometry (no given geometry) at another seed than the calibration's is another
        machine: refused (:func:`symcal.calibration.core.calibration_seed`).
    cse : bool
        Run ``sympy.cse`` on each limb's twists (the expressions are otherwise
        printed as derived).
    source : str, optional
        Where the mechanism came from (catalog name, spec path), for the preamble.
    rank : TrueRank, optional
        A precomputed :func:`~symcal.rank.true_rank.true_rank` result for the same
        mechanism and seed (its ``instance`` is the one emitted).
    calibration : dict, optional
        A ``calibration.json`` dict (:func:`symcal.calibration.core.calibrate_measurements`):
        the module then also holds the calibrated machine (``CALIBRATION``,
        ``calibrated_forward_kinematics``, ``calibrated_inverse_kinematics``,
        ``compensate``, and ``errors="calibrated"`` in the nominal functions).
        Without it the output is the same as before, byte for byte.
    spec_hash : str, optional
        Hash of the spec being emitted; must match the calibration's (:func:`calibration_data`).
    calibration_source : str, optional
        The calibration file's name (preamble, error messages).
    backend : {"numpy", "numba"}
        The code of ``identification_matrix``.  ``"numpy"`` (default): vectorized
        over the batch, numpy only.  ``"numba"``: the same module plus scalar code
        per configuration compiled by numba (``@njit(cache=True)``, at the first
        call), with the same API and errors and a constant ``BACKEND`` (``"numba"``,
        or ``"numpy"`` where numba is not importable: then the module warns once at
        import and runs the numpy code).  The numpy module is the same, byte for
        byte, as before the option existed.

    Returns
    -------
    str
        Python source, deterministic for equal inputs.  Its API:
        ``PARAMETERS``, ``JOINTS``, ``ACTUATED``, ``HOME_ACTUATED``,
        ``HOME_JOINTS``, ``HOME_POSE``, ``HOME_READING``, ``NOMINAL``,
        ``forward_kinematics(actuated, errors=None, return_ok=False)``,
        ``inverse_kinematics(poses, errors=None, reference=None, return_ok=False)``,
        ``identification_matrix(joints)``, ``pose_error(poses, reference)``.
        Every number of the model is read from ``NOMINAL`` at import.

    Raises
    ------
    SpecError
        If ``mechanism`` is not a :class:`Mechanism` or an argument is malformed
        (an unknown ``backend`` too).
    """
    record = module_record(mechanism, seed=seed, cse=cse, source=source, rank=rank, calibration=calibration,
                           spec_hash=spec_hash, calibration_source=calibration_source, backend=backend)
    return python_environment().get_template(TEMPLATE).render(module=record)
