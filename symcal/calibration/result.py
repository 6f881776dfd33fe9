"""THE calibration result and calibration.json: the one result type (:class:`Calibration`, of a
parallel mechanism or of a serial robot), its writer (:meth:`Calibration.to_json`,
:func:`write_json`), the reader and validator of a calibration.json, the spec and robot
fingerprints and the recorded seed.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass, field

import numpy as np

from symcal.calibration.model import MachineState
from symcal.calibration.settings import CALIBRATION_FORMAT, REGROUPING_NOTE
from symcal.errors import escape_text, SpecError, SymcalError
from symcal.model.mechanisms import ALIASES, canonical_name, Mechanism
from symcal.model.parameters import all_parameters, Parameter
from symcal.numeric.instance import Instance


def spec_fingerprint(target) -> str:
    """``sha256:…`` of a spec file's bytes, or of ``catalog:NAME`` for a built-in mechanism.

    A built-in's name is canonical (:func:`~symcal.model.mechanisms.canonical_name`: ``hexapod``,
    ``6-ups`` and ``6-UPS`` are one machine) and wins over a file of the same name, as in
    :func:`~symcal.targets.resolve`."""
    name = canonical_name(target)
    if name is None and isinstance(target, (str, os.PathLike)) and os.path.isfile(target):
        with open(target, "rb") as fh:
            return "sha256:" + hashlib.sha256(fh.read()).hexdigest()
    if name is None:
        name = target.name if isinstance(target, Mechanism) else str(target)
    return "sha256:" + hashlib.sha256(f"catalog:{name}".encode()).hexdigest()


def legacy_fingerprints(target) -> set:
    """The ``spec.hash`` values that calibration.json files written before built-in names were
    canonical recorded for ``target``'s built-in: ``catalog:`` the name as typed, which may have
    been ``target`` or any usual spelling of its built-in (the name or an alias, upper or lower
    case).  Empty for a spec file."""
    name = canonical_name(target)
    if name is None:
        return set()
    spellings = {str(target), name, name.lower()} | {a for alias, v in ALIASES.items() if v == name
                                                   for a in (alias, alias.lower())}
    return {"sha256:" + hashlib.sha256(f"catalog:{v}".encode()).hexdigest() for v in spellings}


def errors_by_limb(errors) -> dict:
    """``{"L1": {"dtheta1": v, …}, …}`` from per-limb dicts by nominal name."""
    return {f"L{i + 1}": {Parameter.parse_nominal(k).name: float(v) for k, v in sorted(
        e.items(), key=lambda kv: Parameter.parse_nominal(kv[0]).sort_key)} for i, e in enumerate(errors)}


def errors_from_json(d: dict, inst: Instance) -> list:
    """Per-limb dicts by nominal name from ``{"L1": {"dtheta1": v}}``."""
    out = [{} for _ in inst.limbs]
    for key, vals in d.items():
        if not (isinstance(key, str) and key.startswith("L") and key[1:].isdigit()) or not 1 <= int(key[1:]) <= len(out):
            raise SpecError(f"errors: limb key must be L1..L{len(out)}, got {key!r}")
        for name, v in vals.items():
            out[int(key[1:]) - 1][Parameter.parse(name).nominal_name] = float(v)
    return out


#: What calibration.json says of its measurement frame and probe, per kind of machine.
MEANINGS = {
    "mechanism": ("pose of the base frame in tracker coordinates (4x4, p_tracker = T p_base)",
                  "pose of the probe in platform coordinates (4x4); position_only: the rotation is not identified"),
    "serial": ("pose of the base link in tracker coordinates (4x4, p_tracker = T p_base)",
               "pose of the probe in tool (tip link) coordinates (4x4); position_only: the rotation is not identified"),
}


@dataclass
class Calibration:
    """Outcome of a calibration, of a parallel mechanism (:func:`~symcal.calibration.identify.calibrate_measurements`)
    or of a serial robot (:func:`~symcal.calibration.serial.calibrate_serial`, ``robot`` set); :meth:`to_json` is
    ``calibration.json``."""

    spec: str
    spec_hash: str
    source: str
    position_only: bool
    noise: dict
    parameters: list
    errors: list  # per limb (a serial robot: its one chain) by nominal name (the identified model)
    frame: np.ndarray
    frame_std: list
    probe: np.ndarray
    probe_std: list
    metrics: dict
    regrouping: dict
    dropped: list
    poses: dict
    singular_values: list
    residuals: dict = field(repr=False, default_factory=dict)
    convergence: list = field(default_factory=list)
    seconds: float = 0.0
    settings: dict = field(default_factory=dict)
    simulation: dict | None = None
    #: covariance of the identified machine values, in the order of ``parameters`` (not in the JSON)
    covariance: np.ndarray | None = field(repr=False, default=None)
    #: the serial robot (:class:`~symcal.serial.urdf.SerialRobot`) calibrated; None for a parallel mechanism
    robot: object = field(repr=False, default=None)

    @property
    def kind(self) -> str:
        """``"serial"`` (a serial robot) or ``"mechanism"`` (a parallel mechanism)."""
        return "mechanism" if self.robot is None else "serial"

    def state(self) -> MachineState:
        return MachineState([dict(e) for e in self.errors], self.frame.copy(), self.probe.copy())

    def to_json(self) -> dict:
        """JSON-ready dict (keys documented in the README, "calibration.json"); a serial robot's has
        ``kind`` and ``chain`` and no top-level ``seed``."""
        from symcal.version import symcal_version

        serial = self.robot is not None
        frame_meaning, probe_meaning = MEANINGS[self.kind]
        return {
            "format": CALIBRATION_FORMAT,
            **({"kind": "serial"} if serial else {}),
            "symcal_version": symcal_version(),
            "spec": {"name": self.spec, "hash": self.spec_hash},
            **({"chain": robot_chain(self.robot)} if serial else {}),
            "data": {"source": self.source, **self.poses},
            "units": {"length": "m", "angle": "rad"},
            "position_only": self.position_only,
            "noise": self.noise,
            "parameters": self.parameters,
            "errors": errors_by_limb(self.errors),
            "measurement_frame": {"matrix": _clean(self.frame.tolist()), "std": self.frame_std,
                                  "meaning": frame_meaning},
            "probe": {"matrix": _clean(self.probe.tolist()), "position": _clean(self.probe[:3, 3].tolist()),
                      "std": self.probe_std, "meaning": probe_meaning},
            "metrics": self.metrics,
            "regrouping_note": REGROUPING_NOTE,
            "regrouping": self.regrouping,
            "dropped": self.dropped,
            "singular_values": self.singular_values,
            "convergence": self.convergence,
            **({} if serial else {"seed": self.settings.get("seed")}),
            "settings": self.settings,
            **({"simulation": self.simulation} if self.simulation is not None else {}),
        }


#: The result of :func:`~symcal.calibration.serial.calibrate_serial`: the one result type.
SerialCalibration = Calibration


def robot_chain(robot) -> dict:
    """calibration.json's ``chain`` of a serial robot: joints, joint names, base and tip links, source."""
    return {"joints": robot.joints, "joint_names": list(robot.joint_names), "base": robot.base, "tip": robot.tip,
            "source": robot.source}


def _clean(x):
    if isinstance(x, list):
        return [_clean(v) for v in x]
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, float) and not math.isfinite(x):
        return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
    return x


def robot_fingerprint(path, robot) -> str:
    """``sha256:…`` of the robot file's bytes and the chain (base, tip): another file or
    another chain of the same file is another robot."""
    h = hashlib.sha256()
    if isinstance(path, (str, os.PathLike)) and os.path.isfile(path):
        with open(path, "rb") as fh:
            h.update(fh.read())
    else:
        h.update(f"robot:{robot.name}".encode())
    h.update(f"\0base={robot.base}\0tip={robot.tip}\0joints={robot.joints}".encode())
    return "sha256:" + h.hexdigest()


def serial_errors_from_json(errors: dict, robot) -> dict:
    """Deviations by nominal name from ``{"L1": {"dtheta1": v, …}}``."""
    if not isinstance(errors, dict) or set(errors) - {"L1"}:
        raise SpecError('errors: expected {"L1": {"dtheta1": value, ...}} (one chain)')
    allowed = {p.name for p in all_parameters(robot.n)}
    out = {}
    for name, v in errors.get("L1", {}).items():
        if name not in allowed:
            raise SpecError(f"errors.L1.{name}: unknown parameter of a {robot.n}-joint chain")
        out[Parameter.parse(name).nominal_name] = float(v)
    return out


def recorded_seed(calibration, where: str = "") -> int | None:
    """The ``seed`` a calibration was made at (calibration.json's ``seed``, a :class:`Calibration`'s
    settings); None when it is not recorded (a file from before symcal recorded it)."""
    seed = calibration.settings.get("seed") if isinstance(calibration, Calibration) else calibration.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        raise SpecError(f"{where}seed: expected a non-negative integer (the seed of the calibration), got {seed!r:.40}")
    return seed


def calibration_seed(calibration, seed: int | None, drawn: bool, name: str, where: str = "") -> int:
    """The seed to use a ``calibration`` at: ``seed``, or when it is None the calibration's (0 if it
    recorded none).  ``drawn``: the geometry of mechanism ``name`` is drawn from the seed (no given
    geometry), so another seed than the calibration's is another machine: refused
    (:class:`SpecError`, naming both seeds)."""
    recorded = recorded_seed(calibration, where)
    if seed is None:
        return 0 if recorded is None else recorded
    if drawn and recorded is not None and seed != recorded:
        raise SpecError(f"{where}seed: the calibration was made at seed {recorded}, not at seed {seed}: {name}'s "
                        f"geometry is drawn from the seed, so seed {seed} is another machine; use seed {recorded} "
                        f"(--seed {recorded}) or give no seed")
    return seed


def load_calibration(d: dict, inst: Instance) -> MachineState:
    """The calibrated state of a ``calibration.json`` dict (or a :class:`Calibration`) on the
    instance ``inst``; refused (:func:`calibration_seed`) when ``inst`` is a drawn geometry at
    another seed than the calibration's."""
    if not isinstance(d, (dict, Calibration)) or (isinstance(d, dict) and d.get("format") != CALIBRATION_FORMAT):
        raise SpecError(f"not a symcal calibration (expected format {CALIBRATION_FORMAT!r})")
    calibration_seed(d, inst.seed, inst.geometry == "random", inst.name)
    if isinstance(d, Calibration):
        return d.state()
    return MachineState(errors_from_json(d["errors"], inst), np.array(d["measurement_frame"]["matrix"], dtype=float),
                        np.array(d["probe"]["matrix"], dtype=float))


def write_json(path, obj) -> None:
    """Write JSON deterministically (sorted keys off: insertion order; 2-space indent) atomically."""
    text = json.dumps(_clean(obj), indent=2, ensure_ascii=False) + "\n"
    tmp = f"{path}.tmp{os.getpid()}"
    try:
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except OSError as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise SymcalError(f"cannot write {path}: {exc.strerror}") from None


# --------------------------------------------------------------------------------------
# reading and validating a calibration.json
# --------------------------------------------------------------------------------------

def read_calibration(path) -> dict:
    """The parsed calibration.json at ``path``; one-line SpecError on a missing file or bad JSON."""
    if not os.path.exists(path):
        raise SpecError(f"{escape_text(path)}: calibration file does not exist")
    if not os.path.isfile(path):
        raise SpecError(f"{escape_text(path)}: not a regular file")
    try:
        with open(path, encoding="utf-8") as fh:
            calibration = json.load(fh)
    except UnicodeDecodeError:
        raise SpecError(f"{escape_text(path)}: not UTF-8 text (expected a calibration.json)") from None
    except json.JSONDecodeError as exc:
        raise SpecError(f"{escape_text(path)}: not JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from None
    except RecursionError:  # json recurses once per level: a hostile or broken file, not a calibration
        raise SpecError(f"{escape_text(path)}: JSON nested too deeply (a calibration.json is a few levels deep)") from None
    if not isinstance(calibration, dict):  # `null` would read as no calibration: an uncalibrated module
        raise SpecError(f"{escape_text(path)}: expected a JSON object (a calibration.json written by symcal calibrate), "
                        f"got {type(calibration).__name__ if calibration is not None else 'null'}")
    return calibration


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
    object of :data:`~symcal.calibration.settings.CALIBRATION_FORMAT` with ``kind`` absent,
    ``"mechanism"`` or ``"serial"``, ``spec.name`` and ``spec.hash`` strings, a boolean
    ``position_only`` and finite noise values >= 0.
    ``where`` (e.g. ``"file.json: "``) starts every message (one line, :class:`SpecError`)."""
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



__all__ = ["MAX_DEVIATION", "MEANINGS", "RIGID_TOL", "SerialCalibration", "calibration_deviations", "calibration_header", "read_calibration", "rigid_transform", "robot_chain", "robot_fingerprint", "serial_errors_from_json", "Calibration", "calibration_seed", "errors_by_limb", "errors_from_json", "legacy_fingerprints", "load_calibration", "recorded_seed", "spec_fingerprint", "write_json"]
