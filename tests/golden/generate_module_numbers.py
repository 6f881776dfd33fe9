"""Write module_numbers.json: golden numbers of generated modules (seed 0).

Per mechanism: 6 closed configurations (sampled, seed 1, stored as joint values),
the generated module's identification_matrix there, and the platform poses its
forward_kinematics gives for their readings.  Generated once on main at 4090bad
(QR-complement kernels) before the closed-form kernels of issue 14; the tests
compare the current modules with it to 1e-12.  Do not regenerate to make a test
pass.

Run:  PYTHONPATH=. python3 tests/golden/generate_module_numbers.py
"""

import importlib.util
import json
import tempfile
from pathlib import Path

import numpy as np

from symcal.emit.module import render_module
from symcal.model.mechanisms import catalog_mechanism
from symcal.numeric.sampling import sample_configurations
from symcal.rank.true_rank import true_rank

MECHANISMS = ("3-RPS", "6-UPS", "3-UPS&UP", "3-PRS")


def main():
    out = {"generated_on": "main 4090bad (QR-complement kernels)", "seed": 0, "mechanisms": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for k, name in enumerate(MECHANISMS):
            mech = catalog_mechanism(name)
            tr = true_rank(mech, seed=0)
            path = Path(tmp) / f"m{k}.py"
            path.write_text(render_module(mech, seed=0, rank=tr), encoding="utf-8")
            spec = importlib.util.spec_from_file_location(f"m{k}", path)
            mod = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(mod)
            joints = np.hstack(sample_configurations(tr.instance, 6, seed=1))
            G = mod.identification_matrix(joints)
            readings = joints[:, mod._ACTUATED_COLUMNS] - mod.HOME_ACTUATED + mod.HOME_READING
            poses, _ = mod.forward_kinematics(readings)
            out["mechanisms"][name] = {
                "parameters": list(mod.PARAMETERS),
                "joints": joints.tolist(),
                "identification_matrix": G.tolist(),
                "readings": readings.tolist(),
                "forward_kinematics": poses.tolist(),
            }
    target = Path(__file__).with_name("module_numbers.json")
    target.write_text(json.dumps(out, indent=None) + "\n", encoding="utf-8")
    print(f"wrote {target}")


if __name__ == "__main__":
    main()
