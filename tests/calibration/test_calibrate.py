"""Simulated calibration (symcal.calibration.study): identification recovers the true poses."""

import math

import pytest

from symcal.calibration import calibrate, format_result
from symcal.cli.app import main
from symcal.errors import SpecError
from symcal.model.mechanisms import catalog_mechanism

# the measurement frame and the probe are unknowns too (12 more than a known frame): 3-UPS&UP needs 24 poses
# 3-RPS: 20 poses (120 rows) for its 39 parameters.  At 14 poses the held-out rms is dominated by
# extrapolation and varies with the seed on every version measured (seeds 0-4: 6-14 urad and 16-35 um,
# before and after the basis-invariant pose choice); at 20 it is 4-8 urad and 17-24 um.
SMALL = {"3-RPS": dict(n_poses=20, n_validation=8), "3-UPS&UP": dict(n_poses=24, n_validation=6)}


@pytest.fixture(scope="module")
def results():
    out = {}
    for name, kw in SMALL.items():
        out[name] = calibrate(catalog_mechanism(name), seed=0, **kw)
    return out


@pytest.fixture(scope="module")
def rps_eq18():
    return calibrate(catalog_mechanism("3-RPS"), seed=0, model="eq18", **SMALL["3-RPS"])


@pytest.mark.parametrize("name", list(SMALL))
def test_heldout_accuracy(results, name):
    r = results[name]
    assert r.position_rms_after <= 3 * r.position_noise
    assert r.position_rms_before >= 10 * r.position_rms_after
    assert r.orientation_rms_after <= 5 * r.orientation_noise
    assert r.orientation_rms_before >= 10 * r.orientation_rms_after
    assert r.iterations["coarse"] >= 1 and r.iterations["fine"] >= 1
    assert math.isfinite(r.condition_number)
    assert r.observability["greedy"]["O1"] >= r.observability["random"]["O1"]


def test_result_json_and_summary(results):
    r = results["3-RPS"]
    d = r.to_json()
    for key in ("position_rms_before", "position_rms_after", "orientation_rms_before", "orientation_rms_after",
                "position_noise", "orientation_noise", "iterations", "condition_number", "observability",
                "parameters", "seconds"):
        assert key in d
    # machine + frame + probe: the 6 + 6 gauge directions (base errors vs frame, platform-side errors vs
    # probe) are removed, so the combined minimal set has the machine's 39 members (12 of them frame/probe)
    assert r.n_parameters == 39
    assert len(d["parameters"]) == 39 - 12
    assert {"name", "identified", "true", "limb", "std", "unit"} <= set(d["parameters"][0])
    assert all(p["limb"].startswith("L") and p["name"].startswith(p["limb"] + ".") for p in d["parameters"])
    text = format_result(r)
    assert "held-out position rms" in text and "vs true" not in text
    assert d["parameters"][0]["name"] in text  # the readable output prints the identified values


def test_eq18_is_worse_conditioned(results, rps_eq18):
    m = results["3-RPS"]
    assert rps_eq18.n_parameters == 45 + 12 and m.n_parameters == 39
    print(f"condition number 3-RPS: minimal ({m.n_parameters}) {m.condition_number:.3g}, "
          f"eq18 + frame + probe ({rps_eq18.n_parameters}) {rps_eq18.condition_number:.3g}")
    assert rps_eq18.condition_number > 1e3 * m.condition_number


def test_position_only():
    r = calibrate(catalog_mechanism("3-RPS"), seed=1, n_poses=30, n_validation=5, position_only=True)
    assert r.orientation_rms_after is None and r.orientation_rms_after_true is None
    assert "orientation" not in format_result(r) and "n/a" not in format_result(r)
    assert r.position_rms_after <= 3 * r.position_noise
    assert r.position_rms_before >= 10 * r.position_rms_after


@pytest.mark.parametrize(
    "kw, text",
    [
        (dict(noise_position=-1e-5), "noise_position"),
        (dict(noise_orientation=float("nan")), "noise_orientation"),
        (dict(n_poses=3), "n_poses"),
        (dict(n_poses=10_000), "n_poses"),
        (dict(n_validation=10_000), "n_validation"),
        (dict(model="full"), "unknown model"),
        (dict(pose_selection="best"), "pose_selection"),
    ],
)
def test_bad_input(kw, text):
    with pytest.raises(SpecError) as exc:
        calibrate(catalog_mechanism("3-RPS"), **kw)
    msg = str(exc.value)
    assert text in msg and "\n" not in msg


def test_cli_requires_data_or_simulate(capsys):
    assert main(["calibrate", "3-RPS"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "symcal: error: give --data FILE (measured poses, see the README) or --simulate"
    with pytest.raises(SystemExit) as ex:
        main(["calibrate", "3-RPS", "--simulate", "--model", "full"])
    assert ex.value.code == 2
    assert main(["calibrate", "3-RPS", "--simulate", "--poses", "2"]) == 2
    assert main(["calibrate", "3-RPS", "--simulate", "--poses", "10000"]) == 2
    assert main(["calibrate", "3-RPS", "--simulate", "--validation", "10000"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 4 and "between 1 and 500" in lines[2] and "between 1 and 500" in lines[3]
