"""Generated Python modules of serial robots (URDF or a serial TOML spec), numpy only.

:func:`render_serial_module` writes one module for a :class:`symcal.serial.urdf.SerialRobot`
from the template ``serial_module.py.jinja``:

* ``NOMINAL`` — the fitted MDH+β instance of the robot (:meth:`SerialRobot.instance`):
  every nominal value of Eq. (1), the mounting of ``K_0`` in the base link, the MDH
  joint values at home, the fixed offset of the measured frame in the tool frame
  (:data:`symcal.serial.robot.TOOL_OFFSET`) and the readings' limits from the URDF;
* ``PARAMETERS`` — the certified minimal set (:func:`symcal.derive.error_model.serial_check`);
* ``forward_kinematics``, ``identification_matrix`` (Eq. 2, about the tool origin),
  ``inverse_kinematics`` (damped Newton within the joint limits, failure flags) and,
  with a calibration of :func:`symcal.calibration.serial.calibrate_serial`,
  ``CALIBRATION``, ``calibrated_forward_kinematics``, ``calibrated_inverse_kinematics``
  and ``compensate``.

Every user string (robot, link and joint names, source) reaches the output as a
``repr()`` literal; numbers are ``repr`` floats.  Same input, same bytes.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from symcal.errors import SpecError
from symcal.model.parameters import KINDS, Parameter, all_parameters
from symcal.emit.environment import python_environment, symcal_version
from symcal.emit.calibrated import calibration_deviations, calibration_header, calibration_transforms
from symcal.emit.literals import matrix_literal, python_literal
from symcal.emit.module import runtime_body

__all__ = ["SERIAL_TEMPLATE", "SerialCalibrationData", "SerialModuleRecord", "render_serial_module",
           "serial_calibration_data", "serial_module_record"]

#: The template of every generated serial module.
SERIAL_TEMPLATE = "serial_module.py.jinja"
_VERSION = re.compile(r"[0-9A-Za-z.+!_-]+")


@dataclass(frozen=True)
class SerialCalibrationData:
    """A validated serial ``calibration.json`` as literals for the template."""

    spec_literal: str
    spec_hash_literal: str
    source_literal: str
    position_only: bool
    noise_position: str
    noise_orientation: str
    errors: tuple  # (name literal, value literal), Eq. (1) order
    slots: tuple  # (link j, kind index, name literal)
    measurement_frame: tuple
    probe: tuple


@dataclass(frozen=True)
class SerialModuleRecord:
    """Everything ``serial_module.py.jinja`` needs; literals are ``repr`` output."""

    version: str
    version_literal: str
    template: str
    robot_literal: str
    source_literal: str
    base_literal: str
    tip_literal: str
    kinds_literal: str
    n: int
    joints: tuple  # literals (URDF joint names)
    parameters: tuple  # literals (certified set)
    error_slots: tuple  # (link j, kind index)
    nominal: tuple  # (name literal, value literal), Eq. (1) order
    mounting: tuple
    tool_offset: tuple
    home: tuple
    limits: tuple  # literal per joint: "None" or "(lo, hi)"
    size_literal: str
    dependent: tuple = ()  # literals: certified columns dependent on this geometry (left out)
    added: tuple = ()  # literals: other MDH+beta columns that restore the rank (numeric decision)
    calibration: SerialCalibrationData | None = None
    #: The runtime modules embedded verbatim, name -> code (symcal.emit.module.runtime_body).
    runtime: dict = None


def serial_calibration_data(calibration, robot, spec_hash: str | None = None,
                            source: str | None = None) -> SerialCalibrationData:
    """Validate a serial ``calibration.json`` dict against ``robot`` and return its literals.

    Raises
    ------
    SpecError
        One line naming the file and the key: not a symcal calibration, a calibration of a
        parallel machine, of another robot (name, joints or hash), unknown parameter names,
        non-finite or implausibly large deviations, a frame or probe that is not rigid.
    """
    where = (source or "calibration") + ": "
    spec, position_only, noise = calibration_header(calibration, where)
    if calibration.get("kind") != "serial":
        raise SpecError(f"{where}kind: a calibration of a parallel machine, not of a serial robot; "
                        "refusing to emit another machine's calibration")
    if spec["name"] != robot.name:
        raise SpecError(f"{where}spec.name: the calibration is of {spec['name']!r:.60}, not of {robot.name!r}; "
                        "refusing to emit another robot's calibration")
    chain = calibration.get("chain")
    want = {"joints": robot.joints, "joint_names": list(robot.joint_names), "base": robot.base, "tip": robot.tip}
    if not isinstance(chain, dict) or any(chain.get(k) != v for k, v in want.items()):
        raise SpecError(f"{where}chain: the calibrated chain differs from {robot.base} -> {robot.tip} "
                        f"({robot.joints}: {', '.join(robot.joint_names)}); refusing")
    if spec_hash is not None and spec["hash"] != spec_hash:
        raise SpecError(f"{where}spec.hash: the robot file differs from the one calibrated ({spec['hash']:.20}... != "
                        f"{spec_hash:.20}...); refusing: recalibrate with this file or give the calibrated one")
    errors = calibration.get("errors")
    if not isinstance(errors, dict) or set(errors) - {"L1"} or not isinstance(errors.get("L1", {}), dict):
        raise SpecError(f"{where}errors: expected {{\"L1\": {{\"dtheta1\": value, ...}}}} (one chain)")
    values = calibration_deviations(errors.get("L1", {}), robot.n, f"{where}errors.L1")
    mats = calibration_transforms(calibration, where)
    return SerialCalibrationData(
        spec_literal=python_literal(spec["name"]), spec_hash_literal=python_literal(spec["hash"]),
        source_literal=python_literal(source),
        position_only=position_only, noise_position=python_literal(float(noise["position"])),
        noise_orientation=python_literal(float(noise["orientation"])),
        errors=tuple((python_literal(p.name), python_literal(v)) for p, v in values),
        slots=tuple((p.index, KINDS.index(p.kind), python_literal(p.name)) for p, _ in values),
        measurement_frame=mats["measurement_frame"], probe=mats["probe"],
    )


#: Configurations (readings uniform within the limits) of the rank check of the module's columns.
RANK_CONFIGS = 40


def independent_parameters(robot, params) -> tuple:
    """``(kept, dependent, added)``: the certified set ``params`` repaired on this robot's geometry.

    Where the robot's numbers have a coincidence the detected conditions do not express (see
    :func:`symcal.serial.analysis.analyze_robot`'s warning), a certified column can be dependent on the others
    here.  A greedy selection in the order certified set, then the other MDH+β parameters of Eq. (1),
    on the unit-scaled stack over :data:`RANK_CONFIGS` readings (rotations per size, as the analysis)
    drops it (``dependent``) and adds the parameters that restore the rank (``added``, a numeric
    decision).  ``kept`` is in model order; for the robots of the README ``dependent == added == ()``.
    """
    from symcal.rank.selection import minimal_selection
    from symcal.serial.analysis import RTOL
    from symcal.serial.model import identification_matrix
    from symcal.serial.referee import referee_samples

    params = tuple(params)
    others = tuple(p for p in all_parameters(robot.n) if p not in set(params))
    order = params + others
    G = identification_matrix(robot, referee_samples(robot, max(RANK_CONFIGS, robot.n + 3), seed=0), order)
    L = robot.size
    G[:, :, [p.kind in ("theta", "alpha", "beta") for p in order]] /= L
    G[:, 3:] *= L
    sel = minimal_selection(np.vstack(list(G)), list(order), rtol=RTOL)
    kept = set(sel.kept)
    return (tuple(sorted(kept, key=lambda p: p.sort_key)), tuple(p for p in params if p not in kept),
            tuple(p for p in others if p in kept))


def serial_module_record(robot, source: str | None = None, calibration=None, spec_hash: str | None = None,
                         calibration_source: str | None = None, algorithm: str = "forward") -> SerialModuleRecord:
    """The typed record of a generated serial module (see :func:`render_serial_module`)."""
    from symcal.serial.model import certified_parameters
    from symcal.serial.urdf import SerialRobot

    if not isinstance(robot, SerialRobot):
        raise SpecError(f"a generated serial module needs a SerialRobot, got {type(robot).__name__}")
    if source is not None and not isinstance(source, str):
        raise SpecError(f"source must be a string or None, got {type(source).__name__}")
    version = symcal_version()
    if not _VERSION.fullmatch(version):
        raise SpecError(f"unexpected symcal version string {version!r}")
    li = robot.instance().limbs[0]
    params, dependent, added = independent_parameters(robot, certified_parameters(robot, algorithm))
    nominal = []
    for j in range(li.n + 2):
        for kind in KINDS if j <= li.n else ("theta", "d"):
            p = Parameter(kind, j)
            if li.limb.is_joint_variable(p):
                continue
            nominal.append((python_literal(p.nominal_name), python_literal(li.nominal[p.nominal_name])))
    limits = tuple("None" if lim is None else f"({python_literal(float(lim[0]))}, {python_literal(float(lim[1]))})"
                   for lim in robot.limits)
    return SerialModuleRecord(
        version=version, version_literal=python_literal(version), template=SERIAL_TEMPLATE,
        robot_literal=python_literal(robot.name), source_literal=python_literal(source), base_literal=python_literal(robot.base),
        tip_literal=python_literal(robot.tip), kinds_literal=python_literal(robot.joints), n=robot.n,
        joints=tuple(python_literal(n) for n in robot.joint_names), parameters=tuple(python_literal(p.name) for p in params),
        error_slots=tuple((p.index, KINDS.index(p.kind)) for p in params), nominal=tuple(nominal),
        mounting=matrix_literal(li.base), tool_offset=matrix_literal(robot.tool_offset), home=tuple(python_literal(x) for x in li.home),
        limits=limits, size_literal=python_literal(robot.size), dependent=tuple(python_literal(p.name) for p in dependent),
        added=tuple(python_literal(p.name) for p in added),
        calibration=None if calibration is None else serial_calibration_data(
            calibration, robot, spec_hash=spec_hash, source=calibration_source),
        runtime={name: runtime_body(name) for name in ("serial", "serial_calibrated")},
    )


def render_serial_module(robot, source: str | None = None, calibration=None, spec_hash: str | None = None,
                         calibration_source: str | None = None) -> str:
    """Generate a standalone numpy module of a serial robot's model.

    Parameters
    ----------
    robot : SerialRobot
        From :func:`symcal.serial.urdf.load_urdf` or a serial TOML spec.
    source : str, optional
        Where the robot came from (for the preamble).
    calibration : dict, optional
        A serial ``calibration.json`` (:func:`symcal.calibration.serial.calibrate_serial`):
        the module then also holds the calibrated robot.
    spec_hash : str, optional
        The hash of the robot file emitted (:func:`symcal.calibration.serial.robot_fingerprint`);
        must match the calibration's.
    calibration_source : str, optional
        The calibration file's name (preamble, error messages).

    Returns
    -------
    str
        Python source (numpy only), deterministic.  API: ``NOMINAL``, ``PARAMETERS``,
        ``JOINTS``, ``LIMITS``, ``HOME_READING``, ``HOME_POSE``,
        ``forward_kinematics(readings, errors=None)``,
        ``identification_matrix(readings, errors=None)``,
        ``inverse_kinematics(poses, errors=None, reference=None, ...)``,
        ``pose_error(poses, reference)``; with a calibration also ``CALIBRATION``,
        ``calibrated_forward_kinematics``, ``calibrated_inverse_kinematics``, ``compensate``.
    """
    record = serial_module_record(robot, source=source, calibration=calibration, spec_hash=spec_hash,
                                  calibration_source=calibration_source)
    return python_environment().get_template(SERIAL_TEMPLATE).render(module=record)
