"""A ``calibration.json`` validated for emission: its header, deviations and rigid transforms as
the literals the templates bake into a module emitted with ``--calibration``."""

from __future__ import annotations

from dataclasses import dataclass


from symcal.errors import SpecError
from symcal.numeric.instance import Instance
from symcal.model.mechanisms import Mechanism
from symcal.model.parameters import KINDS
from symcal.calibration.result import (MAX_DEVIATION, RIGID_TOL, calibration_deviations, calibration_header,  # noqa: F401
                                     calibration_seed, rigid_transform)  # (re-exported: emit.module names them)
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
        The parsed ``calibration.json`` (:meth:`symcal.calibration.result.Calibration.to_json`).
    mechanism : Mechanism
        The mechanism the module is generated for; its name must be the calibrated spec's.
    instance : Instance
        The numeric instance emitted (limb count, joint counts).
    spec_hash : str, optional
        The hash of the spec given to ``emit`` (:func:`symcal.calibration.result.spec_fingerprint`);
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
