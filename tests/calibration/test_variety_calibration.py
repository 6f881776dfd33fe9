"""Calibration of machines on a variety (conditions held by the closure, a translational platform):
Tsai's 3-UPU and the Delta.  Simulated round trips, the refinement of the minimal set at the fitted
machine, the registration of a translational platform, and ``error_scale``."""

import math

import numpy as np
import pytest
from helpers import ROOT

from symcal import calibration as C
from symcal.cli.app import main
from symcal.errors import SpecError
from symcal.numeric.build import build_instance
from symcal.model.mechanisms import catalog_mechanism
from symcal.targets import resolve

NOISE_P, NOISE_O = 1e-5, 2e-6


def _trip(spec, error_scale, n=60):
    mech = resolve(str(ROOT / "examples" / spec))
    inst = build_instance(mech, seed=0)
    data, truth = C.simulate_measurements(mech, n, seed=0, noise_position=NOISE_P, noise_orientation=NOISE_O,
                                          instance=inst, error_scale=error_scale)
    cal = C.calibrate_measurements(mech, data, NOISE_P, NOISE_O, instance=inst)
    return mech, inst, truth, cal


@pytest.fixture(scope="module")
def trips():
    cache = {}

    def get(spec, error_scale):
        if (spec, error_scale) not in cache:
            cache[spec, error_scale] = _trip(spec, error_scale)
        return cache[spec, error_scale]

    return get


@pytest.mark.parametrize("spec, error_scale", [("delta_3ruu.toml", 1.0), ("tsai_3upu.toml", 0.1),
                                               ("planar_3rrr.toml", 1.0)])
def test_round_trip_on_a_variety_reaches_the_noise(trips, spec, error_scale):
    """The same bounds as the paper-family round trips (test_calibration_data.py): held-out within
    3x the per-axis noise, 10x better than before, chi-square near 1.  The planar 3-RRR is
    overconstrained, not on a variety; its nominal machine is special too (its axes are parallel only
    there), and at the default errors it reaches the noise only with the refinement (97.5 µm without)."""
    mech, inst, truth, cal = trips(spec, error_scale)
    m = cal.metrics
    print(f"{spec} x{error_scale}: {m['parameters']} parameters, held-out position {m['position_rms_before']:.3g} -> "
          f"{m['position_rms_after']:.3g} m, orientation {m['orientation_rms_before']:.3g} -> "
          f"{m['orientation_rms_after']:.3g} rad, chi2 {m['chi2_reduced']:.3g}, refinement {m['refinement']}")
    assert C.nominal_is_special(inst) and C.on_variety(inst) == (spec != "planar_3rrr.toml")
    assert m["held_out_poses"] >= 5 and not cal.poses["skipped"] and not m["held_out_failed"]
    assert m["position_rms_after"] <= 3 * NOISE_P and m["orientation_rms_after"] <= 3 * NOISE_O
    assert m["position_rms_before"] >= 10 * m["position_rms_after"]
    assert 0.5 < m["chi2_reduced"] < 2.0
    assert all(p["std"] > 0 and np.isfinite(p["std"]) for p in cal.parameters)


def test_refinement_grows_the_set_off_the_variety(trips):
    """The machine with errors has left the variety: at the fitted machine the combined minimal set is
    larger than at nominal, and the refit is accepted by the chi-square test."""
    mech, inst, truth, cal = trips("delta_3ruu.toml", 1.0)
    ref = cal.metrics["refinement"]
    assert ref["rank_at_estimate"] > ref["rank_at_nominal"]
    first = ref["passes"][0]
    assert first["accepted"] and first["chi2_drop"] > first["chi2_needed"] > 0
    assert cal.metrics["parameters"] == ref["rank_at_estimate"]
    assert any(c["step"] == "refine" for c in cal.convergence)
    assert "re-selected at the fitted machine" in C.format_calibration(cal)


def test_translational_platform_registers_only_the_identified_frame_and_probe(trips):
    """A translational platform confounds the probe position with the frame translation: the
    registration fits only the 9 frame and probe parameters that the nominal model determines
    (fitting all 12 let the probe position drift by ~0.7 m along the null direction, which the true
    machine's small parasitic rotations turned into 0.1-0.3 mm of position error).  At the fitted machine,
    off the variety, the refinement may then identify the probe position, weakly."""
    mech, inst, truth, cal = trips("delta_3ruu.toml", 1.0)
    reg = next(c for c in cal.convergence if c["step"] == "registration")
    assert reg["parameters"] == 9
    assert np.linalg.norm(cal.probe[:3, 3] - np.array(truth["probe"])[:3, 3]) < 0.1


def test_no_refinement_in_the_papers_family():
    """A G-K mechanism is not on a variety: no refinement, the record is None."""
    mech = catalog_mechanism("3-RPS")
    inst = build_instance(mech, seed=0)
    assert not C.on_variety(inst)
    data, _ = C.simulate_measurements(mech, 30, seed=0, instance=inst)
    cal = C.calibrate_measurements(mech, data, NOISE_P, NOISE_O, instance=inst)
    assert cal.metrics["refinement"] is None
    assert not any(c["step"] == "refine" for c in cal.convergence)


def test_error_scale_scales_the_same_draws():
    inst = build_instance(catalog_mechanism("3-RPS"), seed=0)
    one = C.draw_true_errors(inst, np.random.default_rng(5))
    tenth = C.draw_true_errors(inst, np.random.default_rng(5), 0.1)
    assert [set(e) for e in one] == [set(e) for e in tenth]
    for e1, e2 in zip(one, tenth):
        for k in e1:
            assert e2[k] == pytest.approx(0.1 * e1[k], rel=1e-15, abs=0.0)
    _, truth = C.simulate_measurements(catalog_mechanism("3-RPS"), 12, seed=0, error_scale=0.5)
    assert truth["error_scale"] == 0.5


@pytest.mark.parametrize("bad", [0, -1.0, math.nan, math.inf, 11.0, True, "1"])
def test_error_scale_bad_input(bad):
    with pytest.raises(SpecError, match="error_scale"):
        C.check_error_scale(bad)
    with pytest.raises(SpecError, match="error_scale"):
        C.simulate_measurements(catalog_mechanism("3-RPS"), 12, seed=0, error_scale=bad)


@pytest.mark.parametrize("argv", [["simulate", "3-RPS", "-o", "x.csv", "--truth", "t.json", "--error-scale", "0"],
                                  ["calibrate", "3-RPS", "--simulate", "--error-scale", "20"]])
def test_cli_error_scale_bad_input(argv, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "error_scale" in err[0] and "Traceback" not in err[0]
