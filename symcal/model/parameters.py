"""The symbol registry: every error parameter's name, LaTeX and meaning.

Parameters follow the paper's frame index ``j`` of Eq. (1): the transform
``K_j -> K_{j+1}`` (``j = 0..n``) is ``Rot(z_j, θ_j) Trans(z_j, d_j)
Trans(x_{j+1}, a_j) Rot(x_{j+1}, α_j) Rot(y_{j+1}, β_j)`` and the tool
transform ``K_{n+1} -> K_{n+2}`` is ``Rot(z_{n+1}, θ_{n+1}) Trans(z_{n+1}, d_{n+1})``.
Joint ``j`` (``1..n``) is the variable ``θ_j`` (R) or ``d_j`` (P).

Tables, reports and generated code all read this module, so names and column
orders agree everywhere.

>>> p = Parameter("alpha", 3)
>>> p.name, p.latex, p.nominal_name
('dalpha3', '\\\\delta\\\\alpha_{3}', 'alpha3')
>>> Parameter.parse("dtheta0")
Parameter(kind='theta', index=0)
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from symcal.errors import SpecError

#: Parameter kinds in the order of Eq. (1) within one transform.
KINDS = ("theta", "d", "a", "alpha", "beta")

_LATEX = {"theta": r"\theta", "d": "d", "a": "a", "alpha": r"\alpha", "beta": r"\beta"}
_MEANING = {
    "theta": "rotation about z_{j} through A_{j}",
    "d": "translation along z_{j}",
    "a": "translation along x_{j+1}",
    "alpha": "rotation about x_{j+1} through A_{j+1}",
    "beta": "rotation about y_{j+1} through A_{j+1} (Hayati)",
}
#: Which unit twist of Eq. (2) each kind carries: (screw type, axis, point).
#: The axis/point names refer to frame indices offset from j.
_TWIST = {
    "theta": ("line", "w", 0),
    "d": ("free", "w", 0),
    "a": ("free", "u", 1),
    "alpha": ("line", "u", 1),
    "beta": ("line", "v", 1),
}

_COLUMN = {"u": 0, "v": 1, "w": 2}  # axis name -> column of the frame's rotation (x, y, z)

_NAME_RE = re.compile(r"d(theta|d|a|alpha|beta)(0|[1-9][0-9]?)")
#: Names already parsed by :meth:`Parameter.parse` (the validation of every deviation
#: dict of every forward kinematics call parses the same few names).
_PARSED: dict = {}
_NOMINAL_RE = re.compile(r"(theta|d|a|alpha|beta)(0|[1-9][0-9]?)")


@dataclass(frozen=True, order=False)
class Parameter:
    """One geometric parameter ``kind_index`` of Eq. (1) (its error is ``δkind_index``)."""

    kind: str
    index: int

    def __post_init__(self):
        if self.kind not in KINDS:
            raise SpecError(f"unknown parameter kind {self.kind!r}")

    @property
    def name(self) -> str:
        """Error-parameter name, e.g. ``dtheta2``."""
        return f"d{self.kind}{self.index}"

    @property
    def nominal_name(self) -> str:
        """Nominal-value name, e.g. ``theta2`` (the paper's θ_2)."""
        return f"{self.kind}{self.index}"

    @property
    def latex(self) -> str:
        """LaTeX of the error, e.g. ``\\delta\\theta_{2}``."""
        sym = _LATEX[self.kind]
        sep = "" if sym.startswith("\\") else " "  # \delta\theta_{2}, \delta d_{2}
        return rf"\delta{sep}{sym}_{{{self.index}}}"

    @property
    def nominal_latex(self) -> str:
        return rf"{_LATEX[self.kind]}_{{{self.index}}}"

    @property
    def meaning(self) -> str:
        j = self.index
        return _MEANING[self.kind].replace("{j}", str(j)).replace("{j+1}", str(j + 1))

    @property
    def screw_type(self) -> str:
        """``"line"`` (a rotation error) or ``"free"`` (a translation error)."""
        return _TWIST[self.kind][0]

    @property
    def twist_description(self) -> str:
        """Geometric description of the unit twist of Eq. (2), e.g. ``line(A3, u3)``."""
        kind, axis, off = _TWIST[self.kind]
        k = self.index + off
        return f"line(A{k}, {axis}{k})" if kind == "line" else f"free({axis}{k})"

    @property
    def sort_key(self) -> tuple[int, int]:
        """Base-to-end order: by frame index, then θ, d, a, α, β."""
        return (self.index, KINDS.index(self.kind))

    @classmethod
    def parse(cls, name: str) -> "Parameter":
        """Parse an error-parameter name such as ``dalpha3``."""
        if cls is Parameter and isinstance(name, str):
            p = _PARSED.get(name)
            if p is not None:  # parsed before (Parameter is immutable)
                return p
        m = _NAME_RE.fullmatch(name) if isinstance(name, str) else None
        if not m:
            raise SpecError(f"not an error-parameter name: {name!r} (expected e.g. 'dtheta2', 'dd3')")
        p = cls(m.group(1), int(m.group(2)))
        if cls is Parameter and type(name) is str and len(_PARSED) < 4096:
            _PARSED[name] = p
        return p

    @classmethod
    def parse_nominal(cls, name: str) -> "Parameter":
        """Parse a nominal-value name such as ``alpha3`` or ``a1``."""
        m = _NOMINAL_RE.fullmatch(name) if isinstance(name, str) else None
        if not m:
            raise SpecError(
                f"not a nominal parameter name: {name!r} (expected a_j, d_j, alpha_j, theta_j or beta_j, e.g. 'a1')"
            )
        return cls(m.group(1), int(m.group(2)))


def all_parameters(n: int) -> list[Parameter]:
    """All ``5n + 7`` parameters of an n-joint chain in base-to-end order (Eq. 1)."""
    params = [Parameter(k, j) for j in range(n + 1) for k in KINDS]
    params += [Parameter("theta", n + 1), Parameter("d", n + 1)]
    return params


def twist_axis(p: Parameter) -> tuple[str, int, int]:
    """Where the unit twist of Eq. (2) of ``p`` lies, from the table of this module:
    ``(screw type, k, c)`` — a ``"line"`` through the origin ``A_k`` of ``K_k`` along the
    axis in column ``c`` of its rotation (0 = u/x, 1 = v/y, 2 = w/z), or a ``"free"``
    vector (a translation) along that axis.

    >>> twist_axis(Parameter("theta", 2)), twist_axis(Parameter("d", 2))
    (('line', 2, 2), ('free', 2, 2))
    >>> twist_axis(Parameter("a", 2)), twist_axis(Parameter("alpha", 2)), twist_axis(Parameter("beta", 2))
    (('free', 3, 0), ('line', 3, 0), ('line', 3, 1))
    """
    kind, axis, off = _TWIST[p.kind]
    return kind, p.index + off, _COLUMN[axis]


def unit_twist(p: Parameter, origin, axis, line, free):
    """The unit twist of Eq. (2) of ``p`` in any representation of the frames:
    ``origin(k)`` gives ``A_k``, ``axis(k, c)`` the axis in column ``c`` of ``K_k``
    (see :func:`twist_axis`), ``line(r, s)`` the twist ``(r × s; s)`` and ``free(s)``
    the twist ``(s; 0)``.  The origin is asked for first, then the axis.

    >>> frames = {3: ((1, 0, 0), ((1, 0, 0), (0, 1, 0), (0, 0, 1)))}  # K_3: A_3 and u, v, w
    >>> unit_twist(Parameter("alpha", 2), lambda k: frames[k][0], lambda k, c: frames[k][1][c],
    ...            lambda r, s: ("line", r, s), lambda s: ("free", s))
    ('line', (1, 0, 0), (1, 0, 0))
    """
    kind, k, c = twist_axis(p)
    if kind == "line":
        r = origin(k)
        return line(r, axis(k, c))
    return free(axis(k, c))
