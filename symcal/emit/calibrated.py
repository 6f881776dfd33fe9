"""A ``calibration.json`` validated for emission: its header, deviations and rigid transforms as
the literals the templates bake into a module emitted with ``--calibration``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from symcal.errors import SpecError
from symcal.numeric.instance import Instance
from symcal.model.mechanisms import Mechanism
from symcal.model.parameters import KINDS, all_parameters
from symcal.emit.literals import matrix_literal, python_literal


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
