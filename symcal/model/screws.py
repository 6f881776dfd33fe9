"""Twists, wrenches and the reciprocal product: the one 6-vector convention.

symcal uses the paper's convention throughout:

* a **twist** is ``(linear; angular)`` in *axis coordinates*: a line vector
  (rotation about an axis through ``r`` with direction ``s``) is ``(r × s; s)``,
  a free vector (translation along ``s``) is ``(s; 0)``;
* a **wrench** is ``(force; moment)`` in *ray coordinates*: a force along a line
  through ``r`` is ``(s; r × s)``, a couple is ``(0; s)``;
* the **reciprocal product** (virtual work) is the plain dot product
  ``wrench · twist``.

All coordinates are about a reference point; :meth:`Twist.about` and
:meth:`Wrench.about` move it.  Entries of :class:`Twist` and :class:`Wrench` are sympy
expressions; the numeric code uses the same convention through the numpy functions
:func:`line_twists`, :func:`free_twists` and :func:`twists_about` (stacked along the last axis).

>>> from sympy import Matrix
>>> t = Twist.line(point=(1, 0, 0), direction=(0, 0, 1))
>>> t.linear.T, t.angular.T
(Matrix([[0, -1, 0]]), Matrix([[0, 0, 1]]))
>>> w = Wrench.force(point=(1, 0, 0), direction=(0, 1, 0))
>>> w.reciprocal(t)      # the force meets the rotation axis: no virtual work
0
"""

from __future__ import annotations

from dataclasses import dataclass

from typing import TYPE_CHECKING

import sympy as sp

if TYPE_CHECKING:
    import numpy as np

__all__ = ["Twist", "Wrench", "free_twists", "line_twists", "twists_about"]


def _vec3(v) -> sp.ImmutableMatrix:
    m = sp.ImmutableMatrix(v).reshape(3, 1) if not isinstance(v, sp.MatrixBase) else sp.ImmutableMatrix(v)
    if m.shape != (3, 1):
        m = m.reshape(3, 1)
    return m


@dataclass(frozen=True)
class Twist:
    """An instantaneous motion ``(linear; angular)`` about a reference point."""

    linear: sp.ImmutableMatrix
    angular: sp.ImmutableMatrix

    @classmethod
    def line(cls, point, direction) -> "Twist":
        """Unit rotation about the line through ``point`` (relative to the
        reference point) along ``direction``: ``(r × s; s)``."""
        r, s = _vec3(point), _vec3(direction)
        return cls(sp.ImmutableMatrix(r.cross(s)), s)

    @classmethod
    def free(cls, direction) -> "Twist":
        """Unit translation along ``direction``: ``(s; 0)``."""
        return cls(_vec3(direction), sp.ImmutableMatrix.zeros(3, 1))

    @classmethod
    def from_matrix(cls, m) -> "Twist":
        m = sp.ImmutableMatrix(m).reshape(6, 1)
        return cls(m[:3, :], m[3:, :])

    def as_matrix(self) -> sp.ImmutableMatrix:
        """The 6×1 sympy column ``(linear; angular)``."""
        return sp.ImmutableMatrix.vstack(self.linear, self.angular)

    def about(self, offset) -> "Twist":
        """The same twist about a new reference point ``p_new = p_old + offset``:
        ``v_new = v_old + ω × offset``."""
        o = _vec3(offset)
        return Twist(sp.ImmutableMatrix(self.linear + self.angular.cross(o)), self.angular)

    def rotated(self, R) -> "Twist":
        """Coordinates in a rotated frame: ``(R v; R ω)``."""
        R = sp.ImmutableMatrix(R)
        return Twist(R * self.linear, R * self.angular)

    def simplify(self) -> "Twist":
        return Twist(sp.ImmutableMatrix(sp.simplify(self.linear)), sp.ImmutableMatrix(sp.simplify(self.angular)))


@dataclass(frozen=True)
class Wrench:
    """A force system ``(force; moment)`` about a reference point."""

    force_part: sp.ImmutableMatrix
    moment: sp.ImmutableMatrix

    @classmethod
    def force(cls, point, direction) -> "Wrench":
        """Unit force along the line through ``point`` with ``direction``: ``(s; r × s)``."""
        r, s = _vec3(point), _vec3(direction)
        return cls(s, sp.ImmutableMatrix(r.cross(s)))

    @classmethod
    def couple(cls, direction) -> "Wrench":
        """Unit couple about ``direction``: ``(0; s)``."""
        return cls(sp.ImmutableMatrix.zeros(3, 1), _vec3(direction))

    @classmethod
    def from_matrix(cls, m) -> "Wrench":
        m = sp.ImmutableMatrix(m).reshape(6, 1)
        return cls(m[:3, :], m[3:, :])

    def as_matrix(self) -> sp.ImmutableMatrix:
        """The 6×1 sympy column ``(force; moment)``."""
        return sp.ImmutableMatrix.vstack(self.force_part, self.moment)

    def about(self, offset) -> "Wrench":
        """The same wrench about ``p_new = p_old + offset``: ``m_new = m_old - offset × f``."""
        o = _vec3(offset)
        return Wrench(self.force_part, sp.ImmutableMatrix(self.moment - o.cross(self.force_part)))

    def rotated(self, R) -> "Wrench":
        R = sp.ImmutableMatrix(R)
        return Wrench(R * self.force_part, R * self.moment)

    def reciprocal(self, twist: Twist):
        """Virtual work ``force · linear + moment · angular`` (expanded, not simplified)."""
        return sp.expand((self.force_part.T * twist.linear)[0] + (self.moment.T * twist.angular)[0])


def line_twists(points, directions) -> np.ndarray:
    """Unit rotations about the lines through ``points`` along ``directions`` (numpy, ``(..., 3)``
    each): the twists ``(r × s; s)``, shape ``(..., 6)``.

    >>> line_twists([1.0, 0.0, 0.0], [0.0, 0.0, 1.0]).tolist()
    [0.0, -1.0, 0.0, 0.0, 0.0, 1.0]
    """
    import numpy as np  # on first use: `import symcal` loads no numpy (the CLI limits BLAS threads first)

    r, s = np.asarray(points, dtype=float), np.asarray(directions, dtype=float)
    return np.concatenate([np.cross(r, s), np.broadcast_to(s, np.broadcast_shapes(r.shape, s.shape))], axis=-1)


def free_twists(directions) -> np.ndarray:
    """Unit translations along ``directions`` (numpy, ``(..., 3)``): ``(s; 0)``, shape ``(..., 6)``."""
    import numpy as np  # on first use, as in line_twists

    s = np.asarray(directions, dtype=float)
    return np.concatenate([s, np.zeros_like(s)], axis=-1)


def twists_about(twists, offset) -> np.ndarray:
    """The same twists (numpy, ``(..., 6)``) about the reference point ``p_new = p_old + offset``:
    ``v_new = v_old + ω × offset`` (as :meth:`Twist.about`)."""
    import numpy as np  # on first use, as in line_twists

    t = np.asarray(twists, dtype=float)
    return np.concatenate([t[..., :3] + np.cross(t[..., 3:], np.asarray(offset, dtype=float)), t[..., 3:]], axis=-1)
