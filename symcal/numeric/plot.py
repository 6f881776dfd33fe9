"""Pictures of a numeric instance: joint axes and limb wrenches at home.

:func:`home_wrenches` evaluates each limb's exact unit wrenches of actuation and
constraint (Eq. 7, :func:`symcal.derive.wrenches.limb_wrenches`, in the limb frame
``K_m``) at the instance's home and maps them to the base frame;
:func:`plot_instance` draws the joint axes (:meth:`Instance.to_json`) and those
wrenches with matplotlib (an optional dependency, the ``notebooks`` extra).

A wrench ``(f; m)`` with ``f ≠ 0`` is a force (or a screw) along the line
through ``r = f × m / |f|²`` with direction ``f``; ``f = 0`` is a couple about
``m``, drawn at the platform point.

>>> from symcal.model.mechanisms import catalog_mechanism
>>> from symcal.numeric.build import build_instance
>>> inst = build_instance(catalog_mechanism("3-RPS"), seed=0)
>>> [(w.kind, w.screw_type) for w in home_wrenches(inst, 0)]
[('actuation', 'force'), ('constraint', 'force')]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy as sp

from symcal.errors import SymcalError
from symcal.derive.identifiability import analyze_limb
from symcal.derive.variety import offset_values
from symcal.numeric.build import build_instance
from symcal.numeric.instance import Instance
from symcal.numeric.kinematics import limb_fk

__all__ = ["HomeWrench", "home_wrenches", "plot_instance"]


@dataclass(frozen=True)
class HomeWrench:
    """A unit wrench of limb ``limb`` at home, in the base frame.

    ``force``, ``moment``: shape (3,) each, ray coordinates about the base origin
    (``moment = r × force`` for a pure force).  ``point`` is the point of the
    wrench axis closest to the base origin (None for a couple)."""

    limb: int
    kind: str  # "actuation" | "constraint"
    screw_type: str  # "force" | "couple" | "screw"
    force: np.ndarray
    moment: np.ndarray

    @property
    def point(self) -> np.ndarray | None:
        f2 = float(self.force @ self.force)
        return None if f2 == 0.0 else np.cross(self.force, self.moment) / f2

    @property
    def vector(self) -> np.ndarray:
        """``(force; moment)``, shape (6,)."""
        return np.concatenate([self.force, self.moment])


def home_wrenches(instance: Instance, i: int) -> list:
    """The unit wrenches of limb ``i`` of ``instance`` at its home, in the base frame.

    Parameters
    ----------
    instance : Instance
    i : int
        Limb index (0-based, mechanism order).

    Returns
    -------
    list of HomeWrench
        Actuation first (if the limb is actuated), then the constraints, as in
        :attr:`WrenchSystem.all`.
    """
    li = instance.limbs[i]
    a = analyze_limb(li.limb)
    values = {f"q{j}": float(li.home[j - 1]) for j in range(1, li.n + 1)}
    values.update({k: float(v) for k, v in li.nominal.items()})
    if li.limb.has_variety:  # the constants of the relations of a held condition / translational platform
        values.update(offset_values(li.limb, li.home))
    _, frames = limb_fk(instance, i, li.home, frames=True)
    out = []
    for w in a.wrenches.all:
        exprs = w.as_exprs()
        subs = {s: values[s.name] for e in exprs for s in e.free_symbols if s.name in values}
        missing = {s.name for e in exprs for s in e.free_symbols} - set(values)
        if missing:
            raise SymcalError(f"limb {li.limb.name}: no numeric value for {', '.join(sorted(missing))}")
        v = np.array([float(sp.sympify(e).subs(subs)) for e in exprs], dtype=float)
        F = frames[w.frame]
        R, p = F[:3, :3], F[:3, 3]
        f = R @ v[:3]
        m = R @ v[3:] + np.cross(p, f)
        out.append(HomeWrench(i, w.kind, w.screw_type, f, m))
    return out


def plot_instance(target, seed: int = 0, ax=None, wrenches: bool = True, length: float = 0.25):
    """Draw a numeric instance at home: joint axes, legs, and limb wrenches.

    Parameters
    ----------
    target : Mechanism or Instance
        A mechanism (its instance is built with ``seed``) or an instance.
    seed : int
    ax : mpl_toolkits.mplot3d.Axes3D, optional
        Axes to draw into; default a new figure.
    wrenches : bool
        Also draw each limb's wrenches of actuation (solid) and constraint
        (dashed) as lines through their axis, with an arrow along the force;
        couples as arrows at the platform point.
    length : float
        Drawn length of joint-axis arrows; wrench lines are twice as long.

    Returns
    -------
    matplotlib.figure.Figure
        The figure (save it with ``fig.savefig(path)``; in a notebook display the
        saved image, which works with any matplotlib backend).
    """
    try:
        import matplotlib
        from matplotlib.figure import Figure
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise SymcalError("plotting needs matplotlib: pip install 'symcal[notebooks]'") from exc
    inst = target if isinstance(target, Instance) else build_instance(target, seed=seed)
    data = inst.to_json()["instance"]
    if ax is None:  # a figure outside pyplot: no global state, shown only where the caller shows it
        fig = Figure(figsize=(7, 7))
        ax = fig.add_subplot(projection="3d")
    fig = ax.figure
    colors = matplotlib.colormaps["tab10"]
    centre = np.array(data["platform"])[:3, 3]
    for k, l in enumerate(data["limbs"]):
        c = colors(k % 10)
        pts = np.array([j["point"] for j in l["joints"]] + [centre])
        ax.plot(*pts.T, "-", color=c, lw=1.5, label=f"limb {k + 1} ({l['name']})")
        for j in l["joints"]:
            p, s = np.array(j["point"]), np.array(j["direction"])
            ax.quiver(*p, *(length * s), color="red" if j["actuated"] else "0.4", lw=1.2, arrow_length_ratio=0.2)
        if not wrenches:
            continue
        for w in home_wrenches(inst, k):
            style = "-" if w.kind == "actuation" else "--"
            f = w.force / (np.linalg.norm(w.force) or 1.0)
            if w.point is None:  # a couple: an arrow about its axis at the platform point
                mdir = w.moment / np.linalg.norm(w.moment)
                ax.quiver(*centre, *(2 * length * mdir), color=c, linestyle=style, lw=2.0, arrow_length_ratio=0.3)
                continue
            # the point of the wrench axis nearest to the limb's last joint
            last = np.array(l["joints"][-1]["point"])
            r0 = w.point + f * float((last - w.point) @ f)
            seg = np.array([r0 - 2 * length * f, r0 + 2 * length * f])
            ax.plot(*seg.T, style, color=c, lw=2.5, alpha=0.8)
            ax.quiver(*r0, *(length * f), color=c, lw=2.5, arrow_length_ratio=0.3)
    ax.scatter(*centre, color="black", s=20)
    lo, hi = np.array([ax.get_xlim(), ax.get_ylim(), ax.get_zlim()]).T
    ax.set_box_aspect(hi - lo)  # equal scale on the three axes: angles look right
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_zlabel("z")
    ax.legend(loc="upper left", fontsize="small")
    ax.set_title(f"{inst.name}: joint axes (actuated red), wrenches (actuation solid, constraint dashed)",
                 fontsize="small")
    return fig
