"""Calibration from data simulated by an independent model.

The measurements come from a product-of-exponentials model written here, from the
joint lines of ``Instance.to_json()`` only: every limb is
``exp(ε_0) exp(ξ_1 θ_1) exp(ε_1) … exp(ξ_n θ_n) exp(ε_n) M`` with 6 random errors
per link (``ε_k``, twists at home in base coordinates), θ the displacement from
home, the parallel closure solved by scipy, a random tracker frame and a probe.
It shares none of symcal's MDH+β code; symcal must still fit it to the noise.
"""

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from symcal import calibration as C
from symcal.numeric.build import build_instance
from symcal.model.mechanisms import catalog_mechanism
from symcal.calibration.measurements import Measurements
from symcal.numeric.sampling import sample_configurations

NOISE_P, NOISE_O = 1e-5, 2e-6


def hat(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def exp_twist(xi):
    """exp of a twist (v; ω) about the base origin, 4×4."""
    M = np.zeros((4, 4))
    M[:3, :3] = hat(xi[3:])
    M[:3, 3] = xi[:3]
    return expm(M)


class POEMachine:
    def __init__(self, data, rng, size_t=3e-4, size_r=5e-4):
        d = data["instance"]
        self.M = np.array(d["platform"])
        self.limbs = []
        for L in d["limbs"]:
            screws, act = [], []
            for jt in L["joints"]:
                s = np.array(jt["direction"]) / np.linalg.norm(jt["direction"])
                r = np.array(jt["point"])
                screws.append(np.r_[np.cross(r, s), s] if jt["type"] == "R" else np.r_[s, 0, 0, 0])
                act.append(jt["actuated"])
            n = len(screws)
            errs = [np.r_[rng.normal(scale=size_t, size=3), rng.normal(scale=size_r, size=3)] for _ in range(n + 1)]
            self.limbs.append({"screws": screws, "actuated": act, "errors": [exp_twist(e) for e in errs]})

    def limb_pose(self, i, theta):
        L = self.limbs[i]
        T = L["errors"][0].copy()
        for xi, t, E in zip(L["screws"], theta, L["errors"][1:]):
            T = T @ exp_twist(xi * t) @ E
        return T @ self.M

    def closure(self, actuated, passive0):
        """Platform pose for actuated displacements (one per limb), passive displacements from passive0."""
        def split(x):
            thetas, k, a = [], 0, 0
            for L in self.limbs:
                th = []
                for is_act in L["actuated"]:
                    if is_act:
                        th.append(actuated[a])
                        a += 1
                    else:
                        th.append(x[k])
                        k += 1
                thetas.append(th)
            return thetas

        def residual(x):
            th = split(x)
            T0 = self.limb_pose(0, th[0])
            out = []
            for i in range(1, len(self.limbs)):
                Ti = self.limb_pose(i, th[i])
                out.append(np.r_[Ti[:3, 3] - T0[:3, 3], Rotation.from_matrix(Ti[:3, :3] @ T0[:3, :3].T).as_rotvec()])
            return np.concatenate(out)

        sol = least_squares(residual, passive0, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
        assert np.max(np.abs(sol.fun)) < 1e-11, "the POE closure did not converge"
        return self.limb_pose(0, split(sol.x)[0])


@pytest.mark.parametrize("name", ["3-PRS"])
def test_calibrate_data_from_poe_simulator(name):
    mech = catalog_mechanism(name)
    inst = build_instance(mech, seed=0)
    rng = np.random.default_rng(2024)
    poe = POEMachine(inst.to_json(), rng)
    frame = np.eye(4)
    frame[:3, :3] = Rotation.random(random_state=5).as_matrix()
    frame[:3, 3] = [1.5, -2.0, 0.7]
    probe = np.eye(4)
    probe[:3, :3] = Rotation.random(random_state=6).as_matrix()
    probe[:3, 3] = [0.03, -0.02, 0.01]
    n = 70
    S = sample_configurations(inst, n, seed=3)
    readings, P, R = [], [], []
    for k in range(n):
        q = [s[k] for s in S]
        disp = [qi - hi for qi, hi in zip(q, inst.home)]
        actuated = [d[j] for d, L in zip(disp, poe.limbs) for j, a in enumerate(L["actuated"]) if a]
        passive = [d[j] for d, L in zip(disp, poe.limbs) for j, a in enumerate(L["actuated"]) if not a]
        T = frame @ poe.closure(np.array(actuated), np.array(passive)) @ probe
        readings.append(inst.readings(q))
        P.append(T[:3, 3] + rng.normal(scale=NOISE_P, size=3))
        R.append(Rotation.from_rotvec(rng.normal(scale=NOISE_O, size=3)).as_matrix() @ T[:3, :3])
    quat = Rotation.from_matrix(np.array(R)).as_quat()
    data = Measurements(np.array(readings), np.array(P), np.c_[quat[:, 3:], quat[:, :3]], "poe.csv",
                        tuple(range(1, n + 1)))
    cal = C.calibrate_measurements(mech, data, NOISE_P, NOISE_O, instance=inst)
    m = cal.metrics
    print(f"{name} from the POE simulator: held-out position rms {m['position_rms_before']:.3g} -> "
          f"{m['position_rms_after']:.3g} m, orientation {m['orientation_rms_before']:.3g} -> "
          f"{m['orientation_rms_after']:.3g} rad, chi2 {m['chi2_reduced']:.3g}")
    assert not cal.poses["skipped"]
    assert m["position_rms_after"] <= 3 * NOISE_P and m["orientation_rms_after"] <= 3 * NOISE_O
    assert m["position_rms_before"] >= 10 * m["position_rms_after"]
    assert m["orientation_rms_before"] >= 10 * m["orientation_rms_after"]
