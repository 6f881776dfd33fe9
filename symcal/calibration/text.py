"""Text summaries of calibrations (``symcal calibrate``'s output).
"""

from __future__ import annotations

import math

from symcal.calibration.result import Calibration
from symcal.calibration.settings import STRONG_CORRELATION
from symcal.calibration.study import CalibrationResult
from symcal.runtime.so3 import rotation_vector


def format_calibration(cal: Calibration, limit: int | None = None) -> str:
    """A readable summary of a :class:`Calibration` (identified values with their std)."""
    m = cal.metrics
    po = cal.position_only

    def um(x):
        return f"{x * 1e6:.2f} µm"

    def urad(x):
        return f"{x * 1e6:.2f} µrad"

    lines = [
        f"calibration of {cal.spec} from {cal.source} ({'position only' if po else 'full pose'}; lengths in m, angles in rad)",
        f"  poses: {cal.poses['poses']} read, {m['fit_poses']} fitted, {m['held_out_poses']} held out"
        + (f", {len(cal.poses['skipped'])} skipped (closure failed: rows {cal.poses['skipped']})" if cal.poses["skipped"] else "")
        + (f", {len(cal.poses['excluded'])} excluded as outliers" if cal.poses["excluded"] else ""),
        f"  model: {m['parameters']} parameters (truly minimal set of machine + measurement frame + probe, "
        f"from {m['candidates']} candidates)" if m["model"] == "minimal" else f"  model: {m['parameters']} parameters (Eq. 18 set + frame + probe, no selection)",
        f"  stated noise (per axis): {um(cal.noise['position'])}" + ("" if po else f", {urad(cal.noise['orientation'])}"),
        f"  held-out position rms:    before {um(m['position_rms_before'])}  after {um(m['position_rms_after'])}"
        if m["position_rms_before"] is not None else "  held-out: none",
    ]
    if not po and m["orientation_rms_before"] is not None:
        lines.append(f"  held-out orientation rms: before {urad(m['orientation_rms_before'])}  after {urad(m['orientation_rms_after'])}")
    lines += [
        f"  reduced chi-square: {m['chi2_reduced']:.3g}; condition number (scaled): {m['condition_number']:.3g}",
        *([line] if (line := refinement_line(m.get("refinement"))) else []),
        *(f"  WARNING: {w}" for w in m.get("warnings", [])),
        f"  outlier poses (flagged{'' if cal.poses['excluded'] else ', not excluded'}): "
        + (", ".join(f"row {o['row']}" for o in m["outliers"]) or "none"),
        *(["  held-out poses the fit does not predict (blunders in the validation data?): "
           + ", ".join(f"row {o['row']}" for o in m["held_out_outliers"])] if m.get("held_out_outliers") else []),
        f"  strongly correlated pairs (|r| >= {STRONG_CORRELATION}): {len(m['strongly_correlated'])}"
        + "".join(f"\n    {p['a']} ~ {p['b']}: {p['correlation']:+.3f}" for p in m["strongly_correlated"][:5]),
        "  measurement frame (base in tracker): translation " + " ".join(f"{v:+.6f}" for v in cal.frame[:3, 3])
        + ", rotation vector " + " ".join(f"{v:+.6f}" for v in rotation_vector(cal.frame[:3, :3])),
        "  probe (platform coordinates): position " + " ".join(f"{v:+.6f}" for v in cal.probe[:3, 3])
        + ("" if po else ", rotation vector " + " ".join(f"{v:+.6f}" for v in rotation_vector(cal.probe[:3, :3]))),
        "  identified values (regrouped; value ± std):",
    ]
    ps = cal.parameters if limit is None else cal.parameters[:limit]
    for p in ps:
        lines.append(f"    {p['name']:<14} {p['value']:+.4e} ± {p['std']:.1e} {p['unit']}")
    if limit is not None and len(cal.parameters) > limit:
        lines.append(f"    … {len(cal.parameters) - limit} more in the JSON")
    lines.append(f"  time: {cal.seconds:.1f} s")
    return "\n".join(lines)


def refinement_line(refinement) -> str | None:
    """One line on :func:`refine_selection`'s record (``metrics.refinement``), or None."""
    if not refinement or not refinement.get("passes"):
        return None
    ps = refinement["passes"]
    done = sum(1 for q in ps if q["accepted"])
    last = ps[-1]
    why = (f"last pass: {last['parameters']} parameters, chi-square drop {last['chi2_drop']:.3g} "
           f"{'>' if last['accepted'] else '<='} {last['chi2_needed']:.3g}")
    return (f"  minimal set re-selected at the fitted machine, rank {refinement['rank_at_nominal']} at "
            f"nominal -> {refinement['rank_at_estimate']} ({done} of {len(ps)} refits accepted; {why})")


def format_result(res: CalibrationResult) -> str:
    """A readable summary of a :class:`CalibrationResult` (simulated study)."""
    def um(x):
        return f"{x * 1e6:.2f} µm"

    def urad(x):
        return f"{x * 1e6:.2f} µrad"

    o = res.observability
    po = res.position_only
    lines = [
        f"calibration of {res.mechanism} (simulated, seed {res.seed}; lengths in m, angles in rad)",
        f"  model: {res.model}, {res.n_parameters} parameters (machine + measurement frame + probe); {res.n_poses} poses "
        f"({res.pose_selection}), {res.n_validation} held out; {'position only' if po else '6-DOF'} measurement",
        *([f"  poses skipped (closure failed): {len(res.skipped)}"] if res.skipped else []),
        f"  noise (per axis): {um(res.position_noise)}" + ("" if po else f", {urad(res.orientation_noise)}"),
        f"  held-out position rms, against the noisy measurements: before {um(res.position_rms_before)}, "
        f"after {um(res.position_rms_after)}; against the noise-free true poses: {um(res.position_rms_after_true)}",
    ]
    if not po:
        lines.append(
            f"  held-out orientation rms, against the noisy measurements: before {urad(res.orientation_rms_before)}, "
            f"after {urad(res.orientation_rms_after)}; against the noise-free true poses: {urad(res.orientation_rms_after_true)}")
    lines += [
        f"  function evaluations: coarse {res.iterations['coarse']}, fine {res.iterations['fine']}"
        + (f", refine {res.iterations['refine']}" if "refine" in res.iterations else ""),
        *([line] if (line := refinement_line(res.calibration.get("metrics", {}).get("refinement"))) else []),
        f"  condition number (scaled identification matrix): {res.condition_number:.3g}",
        f"  observability O1 / sigma_min: greedy {o['greedy']['O1']:.3g} / {o['greedy']['sigma_min']:.3g}, "
        f"random {o['random']['O1']:.3g} / {o['random']['sigma_min']:.3g}",
        "  identified values (regrouped, ± std) and the true deviation of the same name:",
    ]
    for p in res.parameters:
        lines.append(f"    {p['name']:<14} {p['identified']:+.4e} ± {p['std']:.1e} {p['unit']}   true {p['true']:+.4e}")
    lines.append(f"  time: {res.seconds:.1f} s")
    return "\n".join(lines)


def format_serial_calibration(cal: Calibration) -> str:
    """The calibration of a serial robot as a person reads it."""
    m = cal.metrics
    r = cal.robot
    lines = [f"serial calibration of {r.name} ({r.base} -> {r.tip}, {r.joints}) from {cal.source}: "
             f"{cal.poses['poses']} poses ({m['fit_poses']} fit, {m['held_out_poses']} held out"
             + (f", {len(cal.poses['excluded'])} excluded as outliers" if cal.poses["excluded"] else "") + ")"
             + (", position only" if cal.position_only else ""),
             f"  identified {m['parameters']} parameters: {m['machine_parameters']} of the robot (certified set "
             f"{m['certified']}) + measurement frame and probe; condition number {m['condition_number']:.3g}, "
             f"reduced chi2 {m['chi2_reduced']:.3g}"]

    def mm(v):
        return "-" if v is None else f"{v * 1e3:.4f} mm"

    def mrad(v):
        return "-" if v is None else f"{v * 1e3:.4f} mrad"

    lines.append(f"  held-out position rms: before {mm(m['position_rms_before'])}, after {mm(m['position_rms_after'])} "
                 f"(stated noise {cal.noise['position'] * 1e3:g} mm per axis, {math.sqrt(3) * cal.noise['position'] * 1e3:.4f} mm "
                 "as a 3-D rms)")
    if not cal.position_only:
        lines.append(f"  held-out orientation rms: before {mrad(m['orientation_rms_before'])}, after "
                     f"{mrad(m['orientation_rms_after'])}")
    for p in cal.parameters:
        lines.append(f"    {p['name']:<10} {p['value']: .6e} {p['unit']:<3} ± {p['std']:.1e}")
    lines.append(f"  dropped (combinations of the kept ones): {', '.join(cal.dropped) or '-'}")
    lines.append(f"  outlier poses (flagged{'' if cal.poses['excluded'] else ', not excluded'}): "
                 + (", ".join(f"row {o['row']}" for o in m["outliers"]) or "none"))
    if m.get("held_out_outliers"):
        lines.append("  held-out poses the fit does not predict (blunders in the validation data?): "
                     + ", ".join(f"row {o['row']}" for o in m["held_out_outliers"]))
    for w in m["warnings"]:
        lines.append(f"  WARNING: {w}")
    lines.append(f"  time {cal.seconds:.2f} s")
    return "\n".join(lines)



__all__ = ["format_calibration", "format_serial_calibration", "format_result", "refinement_line"]
