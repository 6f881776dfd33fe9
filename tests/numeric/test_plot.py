"""symcal.numeric.plot: the limb wrenches at home and the instance picture.

Oracle: the joint axis lines of Instance.to_json() (an independent path: the
numeric forward kinematics), against which every evaluated exact wrench must be
reciprocal (plain dot product, Eq. 7) to the limb's passive joint twists, and a
constraint wrench to all of them."""

from __future__ import annotations

import numpy as np
import pytest

from symcal.numeric.build import build_instance
from symcal.model.mechanisms import catalog_mechanism
from symcal.numeric.plot import home_wrenches

MECHANISMS = ["3-RPS", "3-UPS&UP", "6-UPS", "3-PRS", "3-UPU"]


def _twist(joint) -> np.ndarray:
    p, s = np.array(joint["point"]), np.array(joint["direction"])
    return np.concatenate([np.cross(p, s), s]) if joint["type"] == "R" else np.concatenate([s, np.zeros(3)])


@pytest.mark.parametrize("name", MECHANISMS)
def test_home_wrenches_are_reciprocal_to_the_joint_lines(name):
    inst = build_instance(catalog_mechanism(name), seed=1)
    data = inst.to_json()["instance"]
    for i, limb in enumerate(data["limbs"]):
        ws = home_wrenches(inst, i)
        assert ws, limb["name"]
        for w in ws:
            v = w.vector
            assert abs(np.linalg.norm(v)) > 0.5
            for j in limb["joints"]:
                work = float(v @ _twist(j))
                if w.kind == "constraint" or not j["actuated"]:
                    assert abs(work) < 1e-9, (name, i, w.kind, j, work)
                else:
                    assert abs(work) > 1e-3, (name, i, "the actuation wrench does work on the actuated joint")
            if w.screw_type == "force":
                assert abs(float(w.force @ w.moment)) < 1e-9  # zero pitch
                assert np.allclose(np.cross(w.point, w.force), w.moment, atol=1e-9)


def test_plot_draws_axes_and_wrenches(tmp_path):
    pytest.importorskip("matplotlib")
    from symcal.numeric.plot import plot_instance

    mech = catalog_mechanism("3-RPS")
    inst = build_instance(mech, seed=0)
    fig = plot_instance(inst)
    ax = fig.axes[0]
    n_joints = sum(len(l["joints"]) for l in inst.to_json()["instance"]["limbs"])
    n_wrenches = sum(len(home_wrenches(inst, i)) for i in range(len(inst.limbs)))
    arrows = [c for c in ax.collections if type(c).__name__ == "Line3DCollection"]
    assert len(arrows) == n_joints + n_wrenches  # one arrow per joint axis and per wrench
    assert len(ax.lines) == len(inst.limbs) + n_wrenches  # legs and wrench lines
    path = tmp_path / "f.png"
    fig.savefig(path, dpi=40)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
