"""The one 6-vector convention, pinned; law tests for screws."""

import numpy as np
import pytest
import sympy as sp

from symcal.model.screws import Twist, Wrench


def test_convention_is_the_papers():
    # twist (linear; angular): line vector (r x s; s), free vector (s; 0)
    t = Twist.line(point=(0, 2, 0), direction=(0, 0, 1))
    assert list(t.as_matrix()) == [2, 0, 0, 0, 0, 1]
    assert list(Twist.free((1, 0, 0)).as_matrix()) == [1, 0, 0, 0, 0, 0]
    # wrench (force; moment): force (s; r x s), couple (0; s)
    w = Wrench.force(point=(0, 2, 0), direction=(0, 0, 1))
    assert list(w.as_matrix()) == [0, 0, 1, 2, 0, 0]
    assert list(Wrench.couple((0, 1, 0)).as_matrix()) == [0, 0, 0, 0, 1, 0]
    # reciprocal product is the plain dot product: a force does work on a translation along it
    assert w.reciprocal(Twist.free((0, 0, 1))) == 1
    # ... and none on a rotation about an axis it meets
    assert w.reciprocal(Twist.line((0, 2, 5), (1, 0, 0))) == 0


def test_line_twist_is_the_velocity_at_the_reference_point():
    # rotation about z through (1, 0, 0): the origin moves with v = w x (0 - r) = (0, -1, 0)
    t = Twist.line((1, 0, 0), (0, 0, 1))
    assert list(t.linear) == [0, -1, 0]


def _random(rng):
    def v():
        return sp.Matrix([sp.Rational(int(x), 7) for x in rng.integers(-20, 20, 3)])
    return v(), v()


@pytest.mark.parametrize("seed", range(5))
def test_reciprocal_product_invariant_under_change_of_reference_point(seed):
    rng = np.random.default_rng(seed)
    r1, s1 = _random(rng)
    r2, s2 = _random(rng)
    off, _ = _random(rng)
    t = Twist.line(r1, s1)
    w = Wrench.force(r2, s2) 
    w2 = Wrench.from_matrix(w.as_matrix() + Wrench.couple(off).as_matrix())  # a general wrench
    for wr in (w, w2):
        assert sp.simplify(wr.reciprocal(t) - wr.about(off).reciprocal(t.about(off))) == 0


def test_reciprocal_product_invariant_under_rotation():
    a, b = sp.symbols("a b", real=True)
    R = sp.Matrix([[sp.cos(a), -sp.sin(a), 0], [sp.sin(a), sp.cos(a), 0], [0, 0, 1]])
    t = Twist.line((1, b, 2), (0, 1, 1))
    w = Wrench.force((b, 0, 1), (1, 0, 2))
    assert sp.simplify(w.reciprocal(t) - w.rotated(R).reciprocal(t.rotated(R))) == 0


def test_constructors_round_trip_and_are_frozen():
    t = Twist.line((1, 2, 3), (0, 0, 1))
    assert Twist.from_matrix(t.as_matrix()) == t
    w = Wrench.force((1, 2, 3), (1, 0, 0))
    assert Wrench.from_matrix(w.as_matrix()) == w
    with pytest.raises(Exception):
        t.linear = sp.zeros(3, 1)
