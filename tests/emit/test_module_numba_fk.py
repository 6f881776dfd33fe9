"""The numba backend's forward kinematics (``symcal emit --backend numba``, issue 14).

Oracles:

* the numpy module of the same mechanism (its forward kinematics is checked in
  test_module.py against symcal's parallel_fk): the same closed / failed rows, and poses
  and joints equal to 1e-12.  Both solvers converge to a closure residual of ``tol`` =
  1e-12 and then take one more Newton step (the root to rounding, not some point within
  tol); their iterates differ by rounding (Gaussian elimination here, LAPACK there), so
  the answers agree to rounding times the conditioning of the closure, not bitwise
  (measured on 1e5 readings of 3-RPS: at most 3.5e-13, at readings near a fold);
* an independent path: the numpy ``_closure_norm`` of the numba answers (the full
  MDH+beta closure, not the pose formulation the numba code solves) is below tol, and
  the module's inverse kinematics of the numba poses gives back the readings;
* bad input gives the numpy module's ValueErrors.

Each module compiles its forward kinematics at the first call (about 20 s here).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("numba", reason="the numba backend needs numba (pip install 'symcal[numba]')")

from symcal.model.mechanisms import catalog_mechanism  # noqa: E402
from symcal.rank.true_rank import true_rank  # noqa: E402
from symcal.numeric.sampling import sample_configurations  # noqa: E402
from helpers import load_module  # noqa: E402

#: The pose formulation's leg structures: RPS (P actuated, one free R), UPS (two free R,
#: then the actuated P), RUS (R actuated, then two free R); 3-UPS&UP has a leg without
#: an S, so the numpy forward kinematics runs (with the compiled nearest-start search).
MECHANISMS = ["3-RPS", "6-UPS", "examples/hexapod_rus.toml", "3-UPS&UP"]
#: Agreement of the two solvers (see the module docstring).
AGREE = 1e-12


@pytest.fixture(scope="module")
def pairs(numba_pairs):
    """(numpy module, numba module, readings) per mechanism: readings of sampled closed
    configurations plus uniform noise of 0.02 (some are not reachable)."""
    cache = {}

    def get(name):
        if name not in cache:
            numpy_module, numba_module, tr, _ = numba_pairs(name)
            assert numba_module.BACKEND == "numba"
            joints = np.hstack(sample_configurations(tr.instance, 16, seed=2))
            base = joints[:, numpy_module._ACTUATED_COLUMNS] - numpy_module.HOME_ACTUATED + numpy_module.HOME_READING
            rng = np.random.default_rng(5)
            readings = base[rng.integers(0, base.shape[0], size=300)]
            readings = readings + rng.uniform(-0.02, 0.02, size=readings.shape)
            cache[name] = numpy_module, numba_module, readings
        return cache[name]

    return get


def _wrapped(a, b):
    return np.abs(np.remainder(a - b + np.pi, 2.0 * np.pi) - np.pi)


def _compare(numpy_module, numba_module, readings, errors):
    p0, j0, ok0 = numpy_module.forward_kinematics(readings, errors, return_ok=True)
    p1, j1, ok1 = numba_module.forward_kinematics(readings, errors, return_ok=True)
    np.testing.assert_array_equal(ok1, ok0)
    assert ok1.sum() >= 0.8 * len(ok1), "the test readings should mostly be reachable"
    assert np.all(np.isnan(p1[~ok1])) and np.all(np.isnan(j1[~ok1]))
    assert np.max(np.abs(p1[ok1] - p0[ok1])) <= AGREE
    assert np.max(_wrapped(j1[ok1], j0[ok1])) <= AGREE
    # independent path: the full closure of the numba answers (numpy code), and IK back to the readings
    closure = numpy_module._closure_norm(j1[ok1], p1[ok1], numpy_module._offsets(errors))
    assert np.max(closure) <= 1e-12
    return p1[ok1], j1[ok1], ok1


@pytest.mark.parametrize("name", MECHANISMS)
def test_forward_kinematics_matches_numpy(pairs, name):
    numpy_module, numba_module, readings = pairs(name)
    poses, joints, ok = _compare(numpy_module, numba_module, readings, None)
    back, _, reached = numba_module.inverse_kinematics(poses, reference=joints, return_ok=True)
    assert reached.all()
    assert np.max(np.abs(back - readings[ok])) <= 1e-9


@pytest.mark.parametrize("name", ["3-RPS", "6-UPS"])
def test_forward_kinematics_with_errors_matches_numpy(pairs, name):
    """Errors: the S axes need not meet, so most rows are finished by Newton on the full
    closure (compiled too)."""
    numpy_module, numba_module, readings = pairs(name)
    errors = np.random.default_rng(11).normal(0.0, 1e-4, len(numpy_module.PARAMETERS))
    _compare(numpy_module, numba_module, readings[:120], errors)


def test_pose_formulation_is_used(pairs):
    """The compiled solver replaces the numpy one where the legs end in an S."""
    _, numba_module, _ = pairs("3-RPS")
    assert numba_module._pose_solve is numba_module._numba_pose_solve
    assert numba_module._nearest is numba_module._numba_nearest
    assert numba_module._numpy_pose_solve is not numba_module._numba_pose_solve


def test_agreement_to_rounding_on_a_large_batch(numba_pairs):
    """5000 seeded readings of 3-RPS (several blocks, retries from solved rows, starts
    shared by many rows): the same closed rows, answers equal to 1e-12, and the full
    closure residual of both at rounding level (far below tol)."""
    numpy_module, numba_module, tr, _ = numba_pairs("3-RPS")
    joints = np.hstack(sample_configurations(tr.instance, 64, seed=3))
    base = joints[:, numpy_module._ACTUATED_COLUMNS] - numpy_module.HOME_ACTUATED + numpy_module.HOME_READING
    rng = np.random.default_rng(3)
    readings = base[rng.integers(0, base.shape[0], size=5000)] + rng.uniform(-0.02, 0.02, size=(5000, 3))
    p0, j0, ok0 = numpy_module.forward_kinematics(readings, return_ok=True)
    p1, j1, ok1 = numba_module.forward_kinematics(readings, return_ok=True)
    np.testing.assert_array_equal(ok1, ok0)
    assert 0.9 * len(ok0) <= ok0.sum() < len(ok0), "some readings should be unreachable, most reachable"
    assert np.max(np.abs(p1[ok1] - p0[ok1])) <= AGREE
    assert np.max(_wrapped(j1[ok1], j0[ok1])) <= AGREE
    for p, j, ok in ((p0, j0, ok0), (p1, j1, ok1)):
        assert np.max(numpy_module._closure_norm(j[ok], p[ok], numpy_module._offsets(None))) <= 1e-14


def test_nearest_matches_numpy_with_ties(pairs):
    """The pruned search of the numba backend gives the first of equal distances, as
    numpy's argmin: integer pools with repeated rows, goals on half-integers (exact
    ties), goals far outside the pool, a pool of one row."""
    _, numba_module, _ = pairs("3-RPS")
    rng = np.random.default_rng(4)
    pool = rng.integers(-3, 4, size=(300, 3)).astype(float)
    goal = np.vstack([rng.integers(-6, 7, size=(400, 3)) / 2.0, [[50.0, -50.0, 0.0], [-1e3, 0.0, 0.0]]])
    for p in (pool, pool[:1], pool[::-1].copy()):
        np.testing.assert_array_equal(numba_module._numba_nearest(p, goal), numba_module._numpy_nearest(p, goal))


def test_nearest_matches_numpy(pairs):
    _, numba_module, _ = pairs("3-RPS")
    rng = np.random.default_rng(3)
    pool, goal = rng.normal(size=(200, 3)), rng.normal(size=(500, 3))
    np.testing.assert_array_equal(numba_module._numba_nearest(pool, goal), numba_module._numpy_nearest(pool, goal))


@pytest.mark.parametrize("bad, message", [
    (np.zeros((2, 4)), "actuated"),
    (np.full((2, 3), np.nan), "finite"),
])
def test_bad_readings_same_error(pairs, bad, message):
    numpy_module, numba_module, _ = pairs("3-RPS")
    with pytest.raises(ValueError) as numpy_error:
        numpy_module.forward_kinematics(bad)
    with pytest.raises(ValueError) as numba_error:
        numba_module.forward_kinematics(bad)
    assert str(numba_error.value) == str(numpy_error.value)
    assert message in str(numba_error.value)


@pytest.mark.parametrize("kwargs", [{"errors": np.zeros(3)}, {"errors": "calibrated"}, {"max_step": -1.0},
                                    {"max_step": True}])
def test_bad_arguments_same_error(pairs, kwargs):
    numpy_module, numba_module, readings = pairs("3-RPS")
    with pytest.raises(ValueError) as numpy_error:
        numpy_module.forward_kinematics(readings[:2], **kwargs)
    with pytest.raises(ValueError) as numba_error:
        numba_module.forward_kinematics(readings[:2], **kwargs)
    assert str(numba_error.value) == str(numpy_error.value)


def test_calibrated_forward_kinematics(calibrated_3rps_modules):
    """A calibration module (emit --calibration --backend numba): calibrated_forward_kinematics
    equals the numpy module's."""
    numpy_module, numba_module = calibrated_3rps_modules
    joints = np.hstack(sample_configurations(true_rank(catalog_mechanism("3-RPS"), seed=0).instance, 12, seed=4))
    readings = joints[:, numpy_module._ACTUATED_COLUMNS] - numpy_module.HOME_ACTUATED + numpy_module.HOME_READING
    p0, j0, ok0 = numpy_module.calibrated_forward_kinematics(readings, return_ok=True)
    p1, j1, ok1 = numba_module.calibrated_forward_kinematics(readings, return_ok=True)
    np.testing.assert_array_equal(ok1, ok0)
    assert ok1.all()
    assert np.max(np.abs(p1 - p0)) <= AGREE
    assert np.max(_wrapped(j1, j0)) <= AGREE


def test_without_numba_the_numpy_forward_kinematics_runs(pairs, tmp_path, monkeypatch):
    """Without numba the numba module keeps the numpy forward kinematics: bitwise the
    numpy module's answers."""
    numpy_module, numba_module, readings = pairs("3-RPS")
    source = Path(numba_module.__file__).read_text(encoding="utf-8")
    monkeypatch.setitem(sys.modules, "numba", None)  # import numba raises ImportError
    with pytest.warns(RuntimeWarning, match="numba is not importable"):
        module = load_module(source, tmp_path / "without_numba.py")
    assert module.BACKEND == "numpy"
    assert module._pose_solve.__name__ == "_pose_solve" and module._nearest.__name__ == "_nearest"
    p0, j0, ok0 = numpy_module.forward_kinematics(readings[:40], return_ok=True)
    p1, j1, ok1 = module.forward_kinematics(readings[:40], return_ok=True)
    np.testing.assert_array_equal(ok1, ok0)
    np.testing.assert_array_equal(p1, p0)
    np.testing.assert_array_equal(j1, j0)


def test_recompiling_without_the_cache_keeps_each_functions_options(numba_pairs, tmp_path):
    """_nb_uncached (a cache numba cannot load) compiles every function again with the
    options it was declared with: the forward kinematics' helpers stay inlined, the
    ones that allocate nothing stay without reference counting (NRT)."""
    numba_module = numba_pairs("3-RPS")[1]
    module = load_module(Path(numba_module.__file__).read_text(encoding="utf-8"), tmp_path / "uncached.py")

    def options():
        return {f: getattr(module, f).targetoptions for f in module._NB_FUNCTIONS}

    before = options()
    # what an njit() without options would lose
    assert any(o.get("inline") == "always" for o in before.values())
    assert any(o.get("_nrt") is False for o in before.values())
    assert any(o.get("_nrt", True) for o in before.values())  # _pose_rows allocates its scratch
    with pytest.warns(RuntimeWarning, match="could not load its cache"):
        module._nb_uncached(RuntimeError("a cache written under another module name"))
    assert not module._NB_CACHE and options() == before


def test_every_compiled_function_is_listed_for_recompiling(numba_pairs):
    """_NB_FUNCTIONS names every numba function of the module (both templates), so that
    _nb_uncached recompiles them all: a function left out would keep a dispatcher
    bound to the cache numba could not load."""
    from numba.core.registry import CPUDispatcher

    for name in ("3-RPS", "3-UPU"):
        module = numba_pairs(name)[1]
        compiled = {key for key, value in vars(module).items() if isinstance(value, CPUDispatcher)}
        assert compiled == set(module._NB_FUNCTIONS)
        assert len(module._NB_FUNCTIONS) == len(set(module._NB_FUNCTIONS))
