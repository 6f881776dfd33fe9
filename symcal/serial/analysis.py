"""Serial robots: the certified error model and the identifiable counts on a real geometry.

For a serial robot every joint is measured and there is no closure, so the limb
wrench analysis of the paper (Eq. 7, 13) does not apply: the identifiable set is the
certified minimal model of §2.2 (:func:`symcal.derive.error_model.serial_check`, an exact
rank certificate on the chain's joint types and its detected conditions).  On the
robot's own geometry (a URDF: :mod:`symcal.serial.urdf`) three numbers are set side by side:

* ``exact``: the certified rank, an identity in all joint variables and nominal
  dimensions (full pose), proven both ways: at least ``r`` by a nonzero ``r × r``
  minor of the certified columns (over GF(p), at a random point of the detected
  conditions), at most ``r = 4 n_r + 2 n_p + 6`` for any error model.  Where the
  columns fall short of that bound only a lower bound is proven
  (``exact_lower_bound``) and ``exact`` is None: not certified;
* ``symcal``: the numeric rank of the certified model's error twists (Eq. 2) on the
  fitted MDH+β instance, stacked over sampled configurations;
* ``referee``: :func:`symcal.serial.referee.referee_rank`, a complete redundant model
  written independently on the URDF's own numbers.

Position only: the measured point ``target`` (tool-frame coordinates, default the
tool origin) gives 3 rows per configuration.  The certified full-pose set then
loses the three tool rotations (literature: ``4 R + 2 P + 3`` for a point off the
last axis).  A point on the last revolute axis loses two more (``4 R + 2 P + 1``):
rotations about the point leave it in place before the last joint as well as after
it, and the rotation about the axis itself is common to both (it commutes with the
joint's motion), so 3 + 3 − 1 = 5 directions are lost.  The report names the
parameters a greedy selection drops.

Rank threshold: singular values are computed with rotations per robot size and
angular rows times the size (every entry a length of order one) and kept above
:data:`RTOL` × σ₁; the gap σ_r/σ_{r+1} is reported.
"""

from __future__ import annotations

import math
import time

import numpy as np

from symcal.derive.error_model import minimal_model, serial_check
from symcal.figures import resolved_gap, significant
from symcal.model.parameters import all_parameters
from symcal.numeric.instance import limb_frames
from symcal.rank.identification import error_twist
from symcal.rank.selection import minimal_selection
from symcal.numeric.sampling import sample_configurations
from symcal.serial.referee import referee_rank

__all__ = ["RTOL", "OFF_AXIS_TARGET", "analyze_robot", "format_robot_report", "symcal_rank"]

#: Relative singular-value threshold of the symcal path's numeric rank.
RTOL = 1e-9
#: The default off-axis target of the counts table (tool-frame coordinates, metres).
OFF_AXIS_TARGET = (0.05, 0.03, 0.02)
_ROTATIONS = ("theta", "alpha", "beta")


def _finite(x):
    """A gap as the report states it: to :data:`~symcal.figures.FIGURE_DIGITS` significant
    digits; JSON has no infinity, so an infinite gap (no singular value below the rank) is None."""
    return significant(float(x)) if math.isfinite(x) else None


def _svd_rank(A):
    s = np.linalg.svd(A, compute_uv=False)
    if len(s) == 0 or s[0] == 0:
        return 0, math.inf, s
    r = int(np.sum(s > RTOL * s[0]))
    return r, float(resolved_gap(s, r, A.shape)), s


def symcal_rank(robot, params, instance, samples, position_only: bool = False, target=None) -> dict:
    """Numeric rank of symcal's error twists (Eq. 2) of ``params`` on the robot's instance.

    Full pose: the pose error twist of the measured frame; position only: the velocity
    of ``target`` (tool-frame coordinates; default the tool origin).

    Returns
    -------
    dict
        ``rank``, ``gap``, ``columns``, ``lost`` (parameters a greedy selection in
        model order drops: they are combinations of the kept ones).
    """
    li = instance.limbs[0]
    Xinv = np.linalg.inv(robot.tool_offset)
    t = np.r_[np.asarray(target if target is not None else (0.0, 0.0, 0.0), float), 1.0]
    L = robot.size
    rows = []
    for k in range(samples[0].shape[0]):
        F = limb_frames(li, samples[0][k], {})
        c = (F[-1] @ Xinv @ t)[:3]
        E = np.array([error_twist(F, p, c) for p in params]).T
        E[:, [p.kind in _ROTATIONS for p in params]] /= L
        if position_only:
            rows.append(E[:3])
        else:
            E[3:] *= L
            rows.append(E)
    A = np.vstack(rows)
    r, gap, _ = _svd_rank(A)
    sel = minimal_selection(A, list(params), rtol=RTOL)
    return {"rank": r, "gap": gap, "columns": len(params), "lost": [p.name for p in sel.dropped]}


def analyze_robot(robot, configs: int | None = None, seed: int = 0, position_only: bool = False, target=None,
                  timing: bool = False, progress=None, algorithm: str = "forward") -> dict:
    """The JSON-ready report of a serial robot (``kind == "serial"``).

    Parameters
    ----------
    robot : SerialRobot
    configs : int, optional
        Sampled configurations of the numeric ranks (both paths); default 40 (at least
        ``n + 3``, so that 6 rows per configuration can never cap a rank).  Fewer than
        ``n + 3`` raise :class:`~symcal.errors.SampleSizeError`.
    seed : int
    position_only : bool
        Also the position-only counts (at ``target``, default the tool origin).
    target : array_like (3,), optional
        Tool-frame coordinates of the measured point (position only).
    timing : bool
        Add wall times (not byte-deterministic).
    algorithm : {"forward", "backward"}
        The §2.2 pass (:func:`symcal.derive.error_model.minimal_model`).
    """
    say = progress or (lambda msg: None)
    t0 = time.perf_counter()
    limb = robot.limb
    say(f"certifying the serial model of {robot.name} ({robot.joints})")
    model = minimal_model(limb, algorithm)
    check = serial_check(limb, algorithm)
    t_exact = time.perf_counter() - t0
    params = tuple(check.certified)
    say("numeric ranks on the URDF geometry")
    inst = robot.instance(seed)
    configs = _robot_configs(robot, configs)
    samples = sample_configurations(inst, configs, seed)
    full = symcal_rank(robot, params, inst, samples)
    complete = symcal_rank(robot, tuple(all_parameters(robot.n)), inst, samples)  # 5n + 7 columns: a gap to judge
    ref = referee_rank(robot, configs, seed)
    n_r, n_p = robot.joints.count("R"), robot.joints.count("P")
    exact, lower = check.certified_rank, len(check.certified)
    warnings = _warnings(check, full, complete, ref)
    rep = {
        **_chain_entry(robot, model, check, algorithm),
        "counts": {
            "expected": 4 * n_r + 2 * n_p + 6,
            "exact": exact,
            "exact_lower_bound": lower,
            "symcal": full["rank"],
            "referee": ref.rank,
        },
        "rank_check": {"agree": exact is not None and exact == full["rank"] == complete["rank"] == ref.rank,
                       "symcal_complete_rank": complete["rank"], "symcal_complete_columns": complete["columns"],
                       "symcal_complete_gap": _finite(complete["gap"]),
                       "symcal_gap": _finite(full["gap"]), "referee_gap": _finite(ref.gap), "referee_columns": ref.columns,
                       "configurations": configs, "seed": seed, "rtol": RTOL},
        "frames": {
            "base": "the URDF base link frame (the MDH+beta K_0 is a generic frame mounted in it: six base errors)",
            "tool": [[float(x) for x in row] for row in robot.tool],
            "measured_frame_in_tool": [[float(x) for x in row] for row in robot.tool_offset],
        },
        "instance": inst.to_json()["instance"],
        "warnings": warnings,
    }
    if position_only:
        rep["position_only"] = _position_only(robot, params, inst, samples, configs, seed, target, say)
    if timing:
        rep["seconds"] = {"exact": round(t_exact, 3), "total": round(time.perf_counter() - t0, 3),
                          "referee": round(ref.seconds, 3)}
    return rep


def _robot_configs(robot, configs: int | None) -> int:
    """The number of sampled configurations: ``configs``, or the default 40."""
    # every count has at most 6 (n + 2) columns (the referee's): enough configurations that 6 rows
    # each can never cap a rank, with one configuration to spare
    needed = robot.limb.n + 3
    if configs is None:
        configs = max(40, needed)
    elif configs < needed:
        from symcal.errors import SampleSizeError

        raise SampleSizeError(f"--configs {configs} is too few to measure the rank of a {robot.limb.n}-joint robot: "
                              f"use at least {needed} (--configs {needed})")
    return configs


def _chain_entry(robot, model, check, algorithm: str) -> dict:
    """The report's description of the chain and its certified model (``name`` .. ``serial_check``)."""
    limb = robot.limb
    n_r, n_p = robot.joints.count("R"), robot.joints.count("P")
    return {
        "name": robot.name,
        "kind": "serial",
        "source": robot.source,
        "base": robot.base,
        "tip": robot.tip,
        "joints": robot.joints,
        "joint_names": list(robot.joint_names),
        "n": robot.n,
        "n_r": n_r,
        "n_p": n_p,
        "merged_fixed_joints": list(robot.merged),
        "mimic_joints_ignored": list(robot.mimic),
        "tolerances": {"angle_rad": robot_angle_tol(robot), "length_m": robot_length_tol(robot), "size_m": robot.size},
        "detected": [d.to_json() for d in robot.detected],
        "conditions": [str(c) for c in limb.conditions],
        "nominal_fixed": {k: str(v) for k, v in limb.fixed_items},
        "notes": list(robot.notes),
        "structural": [p.name for p in check.certified_structural],
        "encoder_offsets": [p.name for p in model.encoder_offsets],
        "algorithm": algorithm,
        "serial_check": {"rank": check.rank, "full": check.full, "complete": check.complete, "minimal": check.minimal,
                         "removed": [p.name for p in check.removed], "added": [p.name for p in check.added],
                         "dependencies": list(check.dependencies)},
    }


def _warnings(check, full: dict, complete: dict, ref) -> list:
    """What the reader must know before trusting the counts."""
    exact, lower = check.certified_rank, len(check.certified)
    warnings = []
    if exact is None:
        warnings.append(
            f"the exact count is not certified: the MDH+beta columns are proven to reach {lower} only, below the upper "
            f"bound 4R+2P+6 = {check.full}, and MDH+beta is not complete at every geometry (coaxial revolute joints), "
            "so the chain may have more")
    if full["rank"] < lower:
        warnings.append(
            f"the certified set has rank {full['rank']} (not {lower}) on this robot's geometry: "
            f"{', '.join(full['lost'])} depend on the other parameters here. The numbers have a coincidence "
            "that the detected conditions do not express, so do not calibrate with this set as it is")
    if not lower == complete["rank"] == ref.rank:
        warnings.append(f"the counts disagree: exact {exact if exact is not None else f'at least {lower}'}, "
                        f"symcal (all parameters) {complete['rank']}, referee {ref.rank}")
    return warnings


def _position_only(robot, params, inst, samples, configs: int, seed: int, target, say) -> dict:
    """The position-only counts at ``target`` (tool frame, default the tool origin) and why they are what they are."""
    n_r, n_p = robot.joints.count("R"), robot.joints.count("P")
    tgt = tuple(float(x) for x in (target if target is not None else (0.0, 0.0, 0.0)))
    say(f"position-only counts at {tgt}")
    # the count from all 5n + 7 parameters (a complete model); the lost ones named from the certified set
    pos = symcal_rank(robot, tuple(all_parameters(robot.n)), inst, samples, position_only=True, target=tgt)
    pos["lost"] = symcal_rank(robot, params, inst, samples, position_only=True, target=tgt)["lost"]
    pref = referee_rank(robot, configs, seed, position_only=True, target=tgt)
    dist = robot.on_axis(tgt)
    tol = robot_length_tol(robot)
    on = [j for j, d in enumerate(dist, 1) if d <= tol]
    expected = 4 * n_r + 2 * n_p + 3
    why = ["position only: the three rotations of the tool are not measured (4R + 2P + 3 = "
           f"{expected} for a point off the last axis)"]
    if robot.n in on and robot.joints[-1] == "R":
        why.append(f"the target lies on the axis of the last joint {robot.n} (distance {dist[-1]:.2e} m): rotations about "
                   "the point do not move it, neither after the last joint (the tool orientation, 3) nor before it (3); "
                   "the rotation about the axis itself is the same before and after the joint (it commutes with the "
                   f"joint's motion), so 3 + 3 - 1 = 5 are lost instead of 3: 4R + 2P + 1 = {expected - 2} "
                   f"(measured {pos['rank']})")
    elif pos["rank"] != expected:
        why.append(f"{expected - pos['rank']} fewer than 4R + 2P + 3 (see 'lost')")
    return {
        "target": list(tgt),
        "on_axes": on,
        "axis_distances_m": dist,
        "expected_off_axis": expected,
        "symcal": pos["rank"],
        "referee": pref.rank,
        "symcal_gap": _finite(pos["gap"]),
        "referee_gap": _finite(pref.gap),
        "lost": pos["lost"],
        "why": why,
    }


def robot_angle_tol(robot) -> float:
    return robot.angle_tol


def robot_length_tol(robot) -> float:
    return robot.length_tol * robot.size


def _gap(g) -> str:
    return "none below the rank" if g is None else f"{g:.1e}"


def format_robot_report(rep: dict) -> str:
    """The serial report as a person reads it."""
    from symcal.version import symcal_version

    c = rep["counts"]
    lines = [f"symcal {symcal_version()} -- serial robot {rep['name']} ({rep['source']}: {rep['base']} -> {rep['tip']})",
             f"  joints: {rep['joints']}  n={rep['n']} (n_r={rep['n_r']}, n_p={rep['n_p']}), every joint measured: "
             + ", ".join(rep["joint_names"])]
    if rep["merged_fixed_joints"]:
        lines.append(f"  fixed joints merged: {', '.join(rep['merged_fixed_joints'])}")
    if rep["mimic_joints_ignored"]:
        lines.append(f"  mimic joints off the chain (ignored): {', '.join(rep['mimic_joints_ignored'])}")
    t = rep["tolerances"]
    lines.append(f"  exact conditions detected (angles within {t['angle_rad']:.0e} rad, lengths within "
                 f"{t['length_m']:.1e} m = {t['length_m'] / t['size_m']:.0e} x size {t['size_m']:.3f} m):")
    for d in rep["detected"]:
        lines.append(f"    axes {d['axes'][0]}, {d['axes'][1]}: {d['kind']:<13} deviation {d['deviation']:.1e}  -> {d['assumed']}")
    if not rep["detected"]:
        lines.append("    none (a generic chain)")
    for note in rep["notes"]:
        lines.append(f"  note: {note}")
    sc = rep["serial_check"]
    lines.append(f"  certified model: {len(rep['encoder_offsets'])} encoder offsets + {len(rep['structural'])} structural: "
                 + ", ".join(rep["structural"]))
    if sc["removed"] or sc["added"]:
        lines.append(f"  certification repaired the §2.2 set: removed {', '.join(sc['removed']) or '-'}, "
                     f"added {', '.join(sc['added']) or '-'}; " + "; ".join(sc["dependencies"]))
    rc = rep["rank_check"]
    exact = (f"exact (certified) {c['exact']}" if c["exact"] is not None else
             f"exact: not certified (at least {c['exact_lower_bound']}, at most {c['expected']})")
    lines.append(f"  full pose: expected 4R+2P+6 = {c['expected']}; {exact}; on the robot's geometry: "
                 f"symcal {c['symcal']} (all {rc['symcal_complete_columns']} MDH+beta parameters: {rc['symcal_complete_rank']}, "
                 f"gap {_gap(rc['symcal_complete_gap'])}), referee {c['referee']} (gap {_gap(rc['referee_gap'])}, "
                 f"{rc['referee_columns']} columns) -- {'agree' if rc['agree'] else 'DISAGREE'}; "
                 f"{rc['configurations']} configurations, seed {rc['seed']}")
    for w in rep["warnings"]:
        lines.append(f"  WARNING: {w}")
    if "position_only" in rep:
        po = rep["position_only"]
        lines.append(f"  position only at {po['target']} (tool frame): symcal {po['symcal']} (gap {_gap(po['symcal_gap'])}), "
                     f"referee {po['referee']} (gap {_gap(po['referee_gap'])})")
        for w in po["why"]:
            lines.append(f"    {w}")
        if po["lost"]:
            lines.append(f"    not identifiable from the point (combinations of the others): {', '.join(po['lost'])}")
    if "seconds" in rep:
        s = rep["seconds"]
        lines.append(f"  time: exact {s['exact']} s, total {s['total']} s")
    return "\n".join(lines)
