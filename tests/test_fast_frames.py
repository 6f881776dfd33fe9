"""The float fast paths of the kinematics (issue 14) are bitwise the generic ones.

:func:`symcal.geometry.limb_frames` for float64 builds all links of a limb in one
array and caches the nominal trigonometry; :func:`symcal.kinematics` fills the
platform-rotation columns of the closure Jacobian in closed form.  Both must give
exactly (``==``, not approximately) the numbers of the generic formulas
(:func:`~symcal.geometry.mdh_matrix`, :func:`~symcal.geometry.tool_matrix` and the
matrix products), with and without parameter deviations, so that sampling, the true
rank and calibration results are unchanged.
"""

from __future__ import annotations

import numpy as np
import pytest

from symcal.geometry import FLOAT, build_instance, limb_frames, mdh_matrix, tool_matrix
from symcal.kinematics import closure_jacobian
from symcal.mechanisms import catalog_mechanism
from symcal.parameters import all_parameters

MECHANISMS = ["3-RPS", "6-UPS", "3-UPS&UP", "3-PRS"]


def _generic_frames(li, q, errors):
    """Eq. (1) link by link with mdh_matrix / tool_matrix (the generic backend path)."""
    n, kinds = li.n, li.limb.kinds
    F = [li.base]
    for j in range(n + 2):
        vals = []
        for kind in ("theta", "d", "a", "alpha", "beta") if j <= n else ("theta", "d"):
            joint = 1 <= j <= n and ((kind == "theta" and kinds[j - 1] == "R") or (kind == "d" and kinds[j - 1] == "P"))
            v = q[j - 1] if joint else li.nominal[f"{kind}{j}"]
            if f"{kind}{j}" in errors:
                v = v + float(errors[f"{kind}{j}"])
            vals.append(v)
        F.append(F[-1] @ (mdh_matrix(FLOAT, *vals) if j <= n else tool_matrix(FLOAT, *vals)))
    return F


@pytest.mark.parametrize("name", MECHANISMS)
def test_float_frames_are_bitwise_the_generic_ones(name):
    inst = build_instance(catalog_mechanism(name), seed=2)
    rng = np.random.default_rng(5)
    for li in inst.limbs:
        for trial in range(4):
            q = li.home + rng.uniform(-0.4, 0.4, size=li.n)
            names = [p.nominal_name for p in all_parameters(li.n)]
            errors = {} if trial == 0 else {k: float(rng.normal(scale=1e-3)) for k in rng.choice(names, size=6)}
            fast = limb_frames(li, q, errors, FLOAT)
            slow = _generic_frames(li, q, errors)
            assert len(fast) == len(slow) == li.n + 3
            for a, b in zip(fast, slow):
                assert np.array_equal(a, b)


@pytest.mark.parametrize("name", ["3-RPS", "6-UPS"])
def test_closure_jacobian_rotation_columns(name):
    """The platform-rotation columns equal -vee(E [e_k]x) computed with the products."""
    inst = build_instance(catalog_mechanism(name), seed=0)
    J = closure_jacobian(inst, inst.home)
    P = limb_frames(inst.limbs[0], inst.home[0], {}, FLOAT)[-1]
    for i, (li, q) in enumerate(zip(inst.limbs, inst.home)):
        E = limb_frames(li, q, {}, FLOAT)[-1][:3, :3] @ P[:3, :3].T
        for k in range(3):
            S = np.zeros((3, 3))
            S[[2, 0, 1][k], [1, 2, 0][k]], S[[1, 2, 0][k], [2, 0, 1][k]] = 1.0, -1.0
            M = E @ S
            vee = np.array([(M[2, 1] - M[1, 2]) / 2, (M[0, 2] - M[2, 0]) / 2, (M[1, 0] - M[0, 1]) / 2])
            assert np.array_equal(J[6 * i + 3:6 * i + 6, 3 + k], -vee)
