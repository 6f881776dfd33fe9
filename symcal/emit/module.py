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

import re
from dataclasses import dataclass
from importlib import resources

import numpy as np

from symcal.errors import SpecError
from symcal.numeric.instance import Instance
from symcal.numeric.inverse import CLOSED_FORM_PATTERNS, ik_pattern
from symcal.model.mechanisms import Mechanism
from symcal.model.parameters import KINDS, Parameter
from symcal.rank.true_rank import TrueRank, true_rank
from symcal.emit.environment import python_environment, symcal_version
from symcal.emit.calibrated import (  # noqa: F401 (re-exported: symcal.emit.module's names)
    MAX_DEVIATION, RIGID_TOL, CalibrationData, calibration_data, calibration_deviations, calibration_header,
    calibration_seed, calibration_transforms, rigid_transform,
)
from symcal.emit.kernels import (  # noqa: F401 (re-exported)
    Entry, Input, Kernel, LimbTwists, NominalInput, NumbaKernel, Term, _kernel, _KernelPrinter, limb_twists,
    local_limb_twists, structural_values,
)
from symcal.emit.literals import IDENTIFIER, _identifier, matrix_literal, python_literal  # noqa: F401 (re-exported)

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
_VERSION = re.compile(r"[0-9A-Za-z.+!_-]+")
#: Names the numba kernel functions use themselves (module_numba.py.jinja).
_NUMBA_KERNEL_LOCALS = frozenset({"q", "b", "start", "values", "constants", "passive", "errors", "np", "cos", "sin"})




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



def _ranked_instance(mechanism, seed, rank, calibration, calibration_source):
    """The :func:`~symcal.rank.true_rank.true_rank` result emitted (``rank`` or measured at the seed:
    the calibration's for a calibration of this mechanism), checked against the mechanism."""
    spec = calibration.get("spec") if isinstance(calibration, dict) else None
    if isinstance(spec, dict) and spec.get("name") == mechanism.name:  # its seed; another refused before the rank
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
    return tr


def _limb_tables(tr, cse: bool, printer) -> dict:
    """Per limb its columns, literals and kernel: the lists of :class:`ModuleRecord` (by field name)."""
    inst = tr.instance
    out = {name: [] for name in ("parameters", "joints", "actuated", "actuated_columns", "passive_columns",
                                 "error_slots", "limbs", "kernels")}
    parameters, joints = out["parameters"], out["joints"]
    for i, (li, lr) in enumerate(zip(inst.limbs, tr.limbs)):
        number = i + 1
        key = _identifier(f"L{number}")
        params = tuple(Parameter.parse(name) for name in lr.minimal)
        j0, c0 = len(joints), len(parameters)
        for j in range(1, li.n + 1):
            (out["actuated_columns"] if j in li.measured else out["passive_columns"]).append(len(joints))
            if j in li.measured:
                out["actuated"].append(python_literal(f"{key}.q{j}"))
            joints.append(python_literal(f"{key}.q{j}"))
        for p in params:
            parameters.append(python_literal(f"{key}.{p.name}"))
            out["error_slots"].append((i, p.index, KINDS.index(p.kind)))
        out["kernels"].append(_kernel(number, local_limb_twists(inst, i, params), cse, printer))
        pattern = ik_pattern(li.limb)
        if pattern is not None and pattern not in CLOSED_FORM_PATTERNS:
            raise SpecError(f"unexpected inverse-kinematics pattern {pattern!r}")
        out["limbs"].append(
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
    return out


def _checked_functions(mechanism, kernels, printer, backend: str) -> list:
    """The numpy functions the kernels call, after the checks of the wrench count and of the numba
    backend (its functions, its kernel locals)."""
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
    return functions


def _kernel_groups(kernels) -> tuple:
    """The limbs whose kernels are the same code, per group the 0-based limb indices."""
    signatures, groups = {}, []
    for i, k in enumerate(kernels):
        key = (k.inputs, k.nominal, k.terms, k.passive, k.errors, k.n_passive, k.n_errors)
        if key not in signatures:
            signatures[key] = len(groups)
            groups.append([])
        groups[signatures[key]].append(i)
    return tuple(tuple(g) for g in groups)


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
    tr = _ranked_instance(mechanism, seed, rank, calibration, calibration_source)
    inst = tr.instance
    version = symcal_version()
    if not _VERSION.fullmatch(version):
        raise SpecError(f"unexpected symcal version string {version!r}")
    printer = _KernelPrinter()
    tables = _limb_tables(tr, cse, printer)
    kernels = tables["kernels"]
    functions = _checked_functions(mechanism, kernels, printer, backend)
    home_reading = np.asarray(inst.home_readings, dtype=float).reshape(-1)
    if home_reading.shape != (len(tables["actuated_columns"]),):
        raise SpecError(f"home_reading: expected {len(tables['actuated_columns'])} values, got {home_reading.shape}")
    return ModuleRecord(
        backend=backend,
        overconstrained=bool(mechanism.overconstrained),
        wrench_count=sum(6 - k.n_passive for k in kernels),
        groups=_kernel_groups(kernels),
        version=version,
        version_literal=python_literal(version),
        template=TEMPLATE,
        mechanism_literal=python_literal(mechanism.name),
        source_literal=python_literal(source),
        seed=int(inst.seed),
        cse=cse,
        **{name: tuple(values) for name, values in tables.items()},
        home_reading=tuple(python_literal(x) for x in home_reading),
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
        machine: refused (:func:`symcal.calibration.result.calibration_seed`).
    cse : bool
        Run ``sympy.cse`` on each limb's twists (the expressions are otherwise
        printed as derived).
    source : str, optional
        Where the mechanism came from (catalog name, spec path), for the preamble.
    rank : TrueRank, optional
        A precomputed :func:`~symcal.rank.true_rank.true_rank` result for the same
        mechanism and seed (its ``instance`` is the one emitted).
    calibration : dict, optional
        A ``calibration.json`` dict (:func:`symcal.calibration.identify.calibrate_measurements`):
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
