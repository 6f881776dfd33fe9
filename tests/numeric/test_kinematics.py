"""Inverse kinematics and batched forward kinematics of numeric instances.

Oracles: the round trips FK(IK(X)) = X and IK(FK(q)) = q to 1e-10, where FK is
the independent MDH+β forward kinematics of Eq. (1) (:func:`limb_fk`,
:func:`parallel_fk`), while the inverse kinematics works on the
product-of-exponentials form of each limb (closed form + Gauss–Newton).  Four
families (6-UPS, 3-RPS, 3-PRS, 6-PUS), on random instances and on instances
whose copies differ and whose readings at home are not the joint values;
nominal and with deviations of every parameter.  Plus: unreachable poses and
non-closing configurations give ok=False / NaN rows without failing the batch,
and bad input gives one-line SpecErrors.
"""

from __future__ import annotations

import numpy as np
import pytest

from machines import all_errors, mechanism, per_copy_instance
from symcal.errors import SpecError
from symcal.numeric.build import build_instance
from symcal.numeric.forward import forward_kinematics
from symcal.numeric.inverse import ik_pattern, inverse_kinematics
from symcal.numeric.kinematics import limb_fk
from symcal.numeric.sampling import sample_configurations

FAMILIES = ["6-UPS", "3-RPS", "3-PRS", "6-PUS"]
KINDS = ["random", "per-copy"]
TOL = 1e-10
COUNT = 12


@pytest.fixture(scope="module")
def machine():
    cache = {}

    def get(name, kind):
        if (name, kind) not in cache:
            mech = mechanism(name)
            inst = build_instance(mech, seed=0) if kind == "random" else per_copy_instance(mech)
            samples = sample_configurations(inst, COUNT, seed=2)
            poses = np.array([limb_fk(inst, 0, samples[0][k]) for k in range(COUNT)])
            cache[name, kind] = inst, samples, poses
        return cache[name, kind]

    return get


def _limb_poses(inst, joints):
    """End frame of every limb at ``joints`` (list of (B, n_i)), (L, B, 4, 4)."""
    return np.array([[limb_fk(inst, i, q[k]) for k in range(q.shape[0])] for i, q in enumerate(joints)])


def test_closed_form_patterns():
    assert [ik_pattern(mechanism(n).limbs[0]) for n in FAMILIES + ["6-RUS"]] == ["UP", "RP", "PR", "PU", "RU"]
    assert ik_pattern(mechanism("3-UPS&UP").limbs[3]) is None


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("name", FAMILIES)
def test_ik_of_fk_is_q(machine, name, kind):
    """IK(FK(q)) = q: with the sampled configuration as reference exactly; and the
    readings are the instance's readings of q."""
    inst, samples, poses = machine(name, kind)
    actuated, joints, ok = inverse_kinematics(inst, poses, reference=samples, return_ok=True)
    assert ok.all()
    for q, s in zip(joints, samples):
        np.testing.assert_allclose(q, s, rtol=0, atol=TOL)
    expected = np.array([inst.readings([s[k] for s in samples]) for k in range(COUNT)])
    np.testing.assert_allclose(actuated, expected, rtol=0, atol=TOL)
    if kind == "per-copy":
        assert not np.allclose(inst.home_readings, inst.measured_values(inst.home))


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("name", FAMILIES)
def test_fk_of_ik_is_x(machine, name, kind):
    """FK(IK(X)) = X on the home branch: every limb's end frame is X, and the batched
    forward kinematics of the readings gives X and the same joints back."""
    inst, _, poses = machine(name, kind)
    actuated, joints, ok = inverse_kinematics(inst, poses, return_ok=True)
    assert ok.all()
    for ends in _limb_poses(inst, joints):
        np.testing.assert_allclose(ends, poses, rtol=0, atol=TOL)
    got, got_joints, closed = forward_kinematics(inst, actuated)
    assert closed.all()
    np.testing.assert_allclose(got, poses, rtol=0, atol=TOL)
    again, again_joints, ok2 = inverse_kinematics(inst, got, return_ok=True)
    assert ok2.all()
    for a, b, c in zip(again_joints, joints, got_joints):
        np.testing.assert_allclose(a, b, rtol=0, atol=TOL)
        np.testing.assert_allclose(c, b, rtol=0, atol=TOL)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("name", FAMILIES)
def test_round_trip_with_errors(machine, name, kind):
    """With deviations of every parameter (S axes no longer concurrent: Newton from
    the closed form): FK_e(readings) = X and IK_e(X) = readings."""
    inst, samples, _ = machine(name, kind)
    errors = all_errors(inst, 2e-3, seed=5)
    readings = np.array([inst.readings([s[k] for s in samples]) for k in range(COUNT)])
    poses, joints, ok = forward_kinematics(inst, readings, errors=errors)
    assert ok.all()
    actuated, ik_joints, ok2 = inverse_kinematics(inst, poses, errors=errors, reference=joints, return_ok=True)
    assert ok2.all()
    np.testing.assert_allclose(actuated, readings, rtol=0, atol=TOL)
    for a, b in zip(ik_joints, joints):
        np.testing.assert_allclose(a, b, rtol=0, atol=TOL)
    # the nominal IK of those poses is different: the errors matter
    nominal, _ = inverse_kinematics(inst, poses, reference=joints)
    assert np.isnan(nominal).any() or np.max(np.abs(nominal - readings)) > 1e-5


@pytest.mark.parametrize("name", ["3-RPS", "3-PRS"])
def test_unreachable_poses_are_reported(machine, name):
    """A 3-DOF machine reaches a 3-parameter family of poses; a pose moved off it
    gets ok=False and NaN rows, the other poses of the batch are solved."""
    inst, _, poses = machine(name, "per-copy")
    moved = poses.copy()
    moved[1::2, :3, 3] += np.array([0.004, -0.003, 0.002])
    actuated, joints, ok = inverse_kinematics(inst, moved, return_ok=True)
    assert not ok[1::2].any() and ok[0::2].all()
    assert np.isnan(actuated[1::2]).all() and all(np.isnan(q[1::2]).all() for q in joints)
    assert np.isfinite(actuated[0::2]).all()
    single, single_joints, single_ok = inverse_kinematics(inst, moved[1], return_ok=True)
    assert single_ok is False and np.isnan(single).all() and single.shape == (inst.n_measured,)


@pytest.mark.parametrize("name", FAMILIES)
def test_fk_failures_do_not_fail_the_batch(machine, name):
    inst, samples, poses = machine(name, "random")
    readings = np.array([inst.readings([s[k] for s in samples]) for k in range(4)])
    batch = np.concatenate([readings[:2], readings[:1] + 40.0, readings[2:]])
    got, joints, ok = forward_kinematics(inst, batch, block=2)
    assert ok.tolist() == [True, True, False, True, True]
    assert np.isnan(got[2]).all() and all(np.isnan(q[2]).all() for q in joints)
    np.testing.assert_allclose(got[[0, 1, 3, 4]], poses[:4], rtol=0, atol=TOL)


def test_single_pose_and_empty_batch(machine):
    inst, samples, poses = machine("6-UPS", "per-copy")
    actuated, joints = inverse_kinematics(inst, poses[0])
    assert actuated.shape == (6,) and [q.shape for q in joints] == [(6,)] * 6
    pose, fk_joints, ok = forward_kinematics(inst, actuated)
    assert ok and pose.shape == (4, 4)
    np.testing.assert_allclose(pose, poses[0], rtol=0, atol=TOL)
    a0, j0 = inverse_kinematics(inst, np.zeros((0, 4, 4)))
    assert a0.shape == (0, 6) and all(q.shape == (0, 6) for q in j0)


def test_bad_input_one_line_errors(machine):
    inst, samples, poses = machine("3-RPS", "random")
    bad_poses = [np.zeros((2, 3, 4)), "x", np.full((1, 4, 4), np.nan), 2.0 * poses[:1],
                 np.concatenate([poses[:1, :, :], poses[:1]])[:, ::-1]]
    for bad in bad_poses:
        with pytest.raises(SpecError) as info:
            inverse_kinematics(inst, bad)
        assert "\n" not in str(info.value)
    for bad in [[np.zeros(5)] * 2, [np.zeros(4)] * 3, "home"]:
        with pytest.raises(SpecError):
            inverse_kinematics(inst, poses, reference=bad)
    with pytest.raises(SpecError):
        inverse_kinematics(inst, poses, tol=0)
    with pytest.raises(SpecError):
        inverse_kinematics(inst, poses, errors=[{"dfoo1": 1.0}] * 3)
    for bad in [np.zeros((2, 4)), np.full((1, 3), np.inf), "abc", [["a", "b", "c"]]]:
        with pytest.raises(SpecError) as info:
            forward_kinematics(inst, bad)
        assert "\n" not in str(info.value)
    with pytest.raises(SpecError):
        forward_kinematics(inst, np.zeros((1, 3)), block=0)
    with pytest.raises(SpecError):
        forward_kinematics(inst, np.zeros((1, 3)), max_step=-1.0)
    with pytest.raises(SpecError):
        forward_kinematics(inst, np.zeros((1, 3)), errors=[{"dd9": 1.0}] * 3)


def _least_squares_residual(inst, i, pose, starts):
    """Independent referee: the smallest pose residual that scipy's least_squares
    reaches on limb ``i``'s MDH forward kinematics from the given starts."""
    from scipy.optimize import least_squares

    def residual(q):
        return (limb_fk(inst, i, q) - pose)[:3].ravel()  # all 12 entries: no half-turn ambiguity

    return min(float(np.linalg.norm(least_squares(residual, q0, xtol=1e-15, ftol=1e-15, gtol=1e-15).fun)) for q0 in starts)


@pytest.mark.parametrize("name", ["6-UPS", "6-PUS"])
def test_random_poses_of_six_dof_machines(machine, name):
    """Random poses near home (scipy rotation vectors up to 3°, translations up to
    1 cm): the reached ones round-trip through IK and FK; for the others (a PUS leg
    near the boundary of its reach) scipy's least_squares on the MDH model of some
    limb, from home and from random starts, confirms that no joint values reach them."""
    from scipy.spatial.transform import Rotation

    inst, _, _ = machine(name, "per-copy")
    rng = np.random.default_rng(11)
    poses = np.repeat(inst.platform[None], 10, axis=0)
    poses[:, :3, :3] = Rotation.from_rotvec(rng.uniform(-1.0, 1.0, (10, 3)) * np.deg2rad(3.0)).as_matrix() \
        @ inst.platform[:3, :3]
    poses[:, :3, 3] += rng.uniform(-0.01, 0.01, (10, 3))
    readings, joints, ok = inverse_kinematics(inst, poses, return_ok=True)
    assert ok.sum() >= 5
    for ends in _limb_poses(inst, [q[ok] for q in joints]):
        np.testing.assert_allclose(ends, poses[ok], rtol=0, atol=TOL)
    got, _, closed = forward_kinematics(inst, readings[ok])
    assert closed.all()
    np.testing.assert_allclose(got, poses[ok], rtol=0, atol=TOL)
    for k in np.flatnonzero(~ok):
        starts = [li.home + rng.uniform(-0.5, 0.5, li.n) for li in inst.limbs for _ in range(4)]
        worst = max(
            _least_squares_residual(inst, i, poses[k], [li.home] + [s for s in starts if s.shape == li.home.shape])
            for i, li in enumerate(inst.limbs)
        )
        assert worst > 1e-6, f"pose {k} reported unreachable, but least_squares reaches it ({worst:.1e})"
    if name == "6-UPS":
        assert ok.all()


def test_limb_without_closed_form_uses_newton():
    """3-UPS&UP: the passive UP limb has no closed form (Gauss-Newton from home)."""
    inst = build_instance(mechanism("3-UPS&UP"), seed=0)
    samples = sample_configurations(inst, 6, seed=4)
    poses = np.array([limb_fk(inst, 0, samples[0][k]) for k in range(6)])
    readings, joints, ok = inverse_kinematics(inst, poses, reference=samples, return_ok=True)
    assert ok.all()
    for q, s in zip(joints, samples):
        np.testing.assert_allclose(q, s, rtol=0, atol=TOL)
    for ends in _limb_poses(inst, joints):
        np.testing.assert_allclose(ends, poses, rtol=0, atol=TOL)


@pytest.mark.parametrize("kind", KINDS)
def test_rus_legs(machine, kind):
    """6-RUS (crank, U, S; the closed form's subproblem 3): both round trips."""
    inst, samples, poses = machine("6-RUS", kind)
    actuated, joints, ok = inverse_kinematics(inst, poses, reference=samples, return_ok=True)
    assert ok.all()
    for q, s in zip(joints, samples):
        np.testing.assert_allclose(q, s, rtol=0, atol=TOL)
    home_branch, home_joints, ok2 = inverse_kinematics(inst, poses, return_ok=True)
    assert ok2.all()
    for ends in _limb_poses(inst, home_joints):
        np.testing.assert_allclose(ends, poses, rtol=0, atol=TOL)
    errors = all_errors(inst, 1e-3, seed=9)
    got, got_joints, closed = forward_kinematics(inst, actuated, errors=errors)
    assert closed.all()
    back, _, ok3 = inverse_kinematics(inst, got, errors=errors, reference=got_joints, return_ok=True)
    assert ok3.all()
    np.testing.assert_allclose(back, actuated, rtol=0, atol=TOL)
