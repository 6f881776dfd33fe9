"""The numba backend of generated modules (``symcal emit --backend numba``, issue 14).

Oracle: the numpy module of the same mechanism (itself checked against golden numbers
and the previous algorithm in test_module_kernels.py): G to 1e-12 relative to max |G|
on sampled closed configurations (several blocks of ``_CHUNK``), the same ValueErrors
for bad input and at singular configurations (the same message: which limb, which
configuration, which block first).  Also: the numpy fallback without numba, numba's
cache (written when the module is imported by its name, loaded by the next process,
dropped with a warning when it cannot be loaded, skipped where it cannot be written),
and the CLI / API option.  Each module compiles in some seconds at its first call.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from helpers import ROOT

numba = pytest.importorskip("numba", reason="the numba backend needs numba (pip install 'symcal[numba]')")

from symcal.cli.app import main  # noqa: E402
from symcal.emit.module import render_module  # noqa: E402
from symcal.errors import SpecError  # noqa: E402
from symcal.model.mechanisms import catalog_mechanism  # noqa: E402
from symcal.rank.true_rank import true_rank  # noqa: E402
from symcal.numeric.sampling import sample_configurations  # noqa: E402
from helpers import load_module  # noqa: E402

#: S-ending limbs with one (3-RPS, 3-PRS) and two (6-UPS, 6-RUS) free joints before the S,
#: QR complements (the UP leg of 3-UPS&UP), an overconstrained mechanism (3-RRR).
MECHANISMS = ["3-RPS", "3-UPS&UP", "6-UPS", "3-PRS", "3-RRR", "examples/hexapod_rus.toml"]


@pytest.fixture(scope="module")
def pairs(numba_pairs):
    """(numpy module, numba module, closed configurations, directory) per mechanism."""
    cache = {}

    def get(name):
        if name not in cache:
            numpy_module, numba_module, tr, d = numba_pairs(name)
            joints = np.hstack(sample_configurations(tr.instance, 8, seed=1))
            cache[name] = numpy_module, numba_module, joints, d
        return cache[name]

    return get


def _message(function, *args, **kwargs) -> str:
    with pytest.raises(ValueError) as info:
        function(*args, **kwargs)
    return str(info.value)


@pytest.mark.parametrize("name", MECHANISMS)
def test_numba_equals_numpy_on_closed_configurations(pairs, name):
    numpy_module, numba_module, joints, d = pairs(name)
    assert numba_module.BACKEND == "numba" and not hasattr(numpy_module, "BACKEND")
    assert "BACKEND" in numba_module.__all__
    for attribute in ("PARAMETERS", "JOINTS", "ACTUATED"):
        assert getattr(numba_module, attribute) == getattr(numpy_module, attribute)
    count = 2 * numba_module._CHUNK + 37  # whole blocks and a partial one
    q = np.tile(joints, (count // joints.shape[0] + 1, 1))[:count]
    reference = numpy_module.identification_matrix(q)
    G = numba_module.identification_matrix(q)
    assert G.shape == reference.shape == (count, 6, len(numpy_module.PARAMETERS))
    assert np.max(np.abs(G - reference)) <= 1e-12 * np.max(np.abs(reference))
    # out=, also a strided view and a Fortran-ordered input
    out = np.full((count, 6, len(numpy_module.PARAMETERS)), np.nan)
    assert numba_module.identification_matrix(np.asfortranarray(q), out=out) is out
    np.testing.assert_array_equal(out, G)
    wide = np.zeros((count, 6, 2 * len(numpy_module.PARAMETERS)))
    view = wide[:, :, ::2]
    numba_module.identification_matrix(q, out=view)
    np.testing.assert_array_equal(view, G)
    assert len(numba_module._nb_identification.signatures) == 1  # the view went through a C array
    assert numba_module.identification_matrix(q[:0]).shape == (0, 6, len(numpy_module.PARAMETERS))
    # loaded without registering it in sys.modules: numba writes no cache (it could not load it)
    assert not list(d.glob("__pycache__/*.nbi"))


def test_the_numpy_code_is_the_default_and_kept_in_the_numba_module():
    mech = catalog_mechanism("3-RPS")
    tr = true_rank(mech, seed=0)
    default = render_module(mech, seed=0, rank=tr)
    assert render_module(mech, seed=0, rank=tr, backend="numpy") == default
    numba_source = render_module(mech, seed=0, rank=tr, backend="numba")
    assert "# backend: numba" in numba_source and "numba" not in default
    # the numba module is the numpy one plus the backend: a header line, its imports, an __all__ entry and the
    # {% if module.backend == "numba" %} block at the end of module.py.jinja
    header = "# backend: numba (identification_matrix and forward_kinematics compiled by numba; numpy code without it)\n"
    start = numba_source.index("\n\n# -----------------------------------------------------------------------"
                               "---------------\n# The numba backend:")
    last = "    _pose_solve, _nearest = _numba_pose_solve, _numba_nearest\n"  # the backend choice ends the block
    end = numba_source.index(last) + len(last)
    assert "# Compiled backend (numba)" in numba_source[start:start + 600]
    stripped = numba_source[:start] + numba_source[end:]
    stripped = stripped.replace(header, "", 1).replace('    "BACKEND",\n', "", 1)
    assert stripped.replace("import sys\nimport warnings\n\nimport numpy as np\n", "import numpy as np\n", 1) == default
    with pytest.raises(SpecError, match="backend must be one of numpy, numba, got 'cuda'"):
        render_module(mech, seed=0, rank=tr, backend="cuda")


@pytest.mark.parametrize("bad", [
    lambda m: np.zeros(len(m.JOINTS)),  # 1-D
    lambda m: np.zeros((3, len(m.JOINTS) + 1)),
    lambda m: np.full((2, len(m.JOINTS)), np.nan),
    lambda m: [["a"] * len(m.JOINTS)],
])
def test_bad_joints_give_the_numpy_errors(pairs, bad):
    numpy_module, numba_module, _, _ = pairs("3-RPS")
    q = bad(numpy_module)
    assert _message(numba_module.identification_matrix, q) == _message(numpy_module.identification_matrix, q)


def test_bad_out_gives_the_numpy_errors(pairs):
    numpy_module, numba_module, joints, _ = pairs("3-RPS")
    shape = (joints.shape[0], 6, len(numpy_module.PARAMETERS))
    frozen = np.zeros(shape)
    frozen.flags.writeable = False
    for out in (np.zeros(shape[:2] + (shape[2] + 1,)), np.zeros(shape, dtype=np.float32), frozen, [[0.0]]):
        text = _message(numba_module.identification_matrix, joints, out=out)
        assert text.startswith("out: expected a writeable float64 array")
        assert text == _message(numpy_module.identification_matrix, joints, out=out)


def test_singular_limb_is_reported_as_by_numpy(pairs):
    numpy_module, numba_module, _, _ = pairs("6-UPS")
    chunk = numba_module._CHUNK
    joints = np.repeat(numba_module.HOME_JOINTS[None], 3 * chunk, axis=0)
    joints[chunk + 9, 2] = 0.0  # the leg of limb 1 at zero length: its U and S twists are dependent
    joints[chunk + 3, 6 + 2] = 0.0  # limb 2, earlier in the block: the lowest limb number is reported
    joints[2 * chunk + 1, 2] = 0.0  # a later block: not reached
    text = _message(numba_module.identification_matrix, joints)
    assert text == _message(numpy_module.identification_matrix, joints)
    assert text == (f"identification_matrix: limb L1 is singular at configuration {chunk + 9} "
                    f"(its passive joint twists are dependent)")


@pytest.mark.parametrize("name", ["3-RPS", "3-RRR"])
def test_dependent_wrenches_are_reported_as_by_numpy(tmp_path, name):
    """With _WRENCH_DET_MIN above any |det| every configuration has dependent wrenches
    (set before the first call: numba compiles the module's constants in); a singular
    limb in the same block is reported instead, as by the numpy code."""
    mech = catalog_mechanism(name)
    tr = true_rank(mech, seed=0)
    numpy_module = load_module(render_module(mech, seed=0, rank=tr), tmp_path / "dependent_numpy.py")
    numba_module = load_module(render_module(mech, seed=0, rank=tr, backend="numba"), tmp_path / "dependent_numba.py")
    for module in (numpy_module, numba_module):
        module._WRENCH_DET_MIN = np.inf
    joints = np.hstack(sample_configurations(tr.instance, 4, seed=1))
    text = _message(numba_module.identification_matrix, joints)
    assert text == _message(numpy_module.identification_matrix, joints)
    assert "wrenches of actuation and constraint" in text and text.endswith("configuration 0")
    if name == "3-RPS":  # the prismatic leg of limb 3 at zero length in configuration 2: its R and S twists meet
        joints[2, 11] = 0.0
        text = _message(numba_module.identification_matrix, joints)
        assert text == _message(numpy_module.identification_matrix, joints)
        assert text.startswith("identification_matrix: limb L3 is singular at configuration 2")


def test_calibration_module(calibrated_3rps_modules):
    """emit --calibration --backend numba: the same G as the numpy module (nominal model)."""
    numpy_module, numba_module = calibrated_3rps_modules
    tr = true_rank(catalog_mechanism("3-RPS"), seed=0)
    assert numba_module.BACKEND == "numba" and numba_module.CALIBRATION == numpy_module.CALIBRATION
    joints = np.hstack(sample_configurations(tr.instance, 24, seed=2))
    reference = numpy_module.identification_matrix(joints)
    assert np.max(np.abs(numba_module.identification_matrix(joints) - reference)) <= 1e-12 * np.max(np.abs(reference))


def test_without_numba_the_module_warns_once_and_runs_numpy(pairs, tmp_path, monkeypatch):
    numpy_module, _, joints, d = pairs("3-RPS")
    source = (d / "3_RPS_numba.py").read_text()
    monkeypatch.setitem(sys.modules, "numba", None)  # import numba raises ImportError
    with pytest.warns(RuntimeWarning, match="numba is not importable") as record:
        module = load_module(source, tmp_path / "without_numba.py")
    assert sum("numba is not importable" in str(w.message) for w in record) == 1
    assert module.BACKEND == "numpy"
    assert module.identification_matrix is module._numpy_identification_matrix
    np.testing.assert_array_equal(module.identification_matrix(joints), numpy_module.identification_matrix(joints))


_CHILD = textwrap.dedent("""
    import importlib.util, json, sys, warnings
    import numpy as np
    path, name, register = sys.argv[1], sys.argv[2], sys.argv[3] == "1"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    if register:
        sys.modules[name] = module
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        spec.loader.exec_module(module)
        G = module.identification_matrix(np.load(sys.argv[4]))
    np.save(sys.argv[5], G)
    stats = module._nb_identification.stats
    options = {f: sorted((k, str(v)) for k, v in getattr(module, f).targetoptions.items()) for f in module._NB_FUNCTIONS}
    print(json.dumps({"hits": sum(stats.cache_hits.values()), "misses": sum(stats.cache_misses.values()),
                      "warnings": [str(w.message) for w in caught], "cached": module._NB_CACHE,
                      "options": options}))
""")


def _child(tmp_path, path, name, register=True, env=None):
    G = tmp_path / f"{name}.npy"
    run = subprocess.run([sys.executable, "-c", _CHILD, str(path), name, "1" if register else "0",
                          str(tmp_path / "joints.npy"), str(G)], capture_output=True, text=True,
                         env={**os.environ, **(env or {})}, timeout=600)
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout.strip().splitlines()[-1]), np.load(G)


def test_cache_is_written_loaded_and_dropped_when_unloadable(pairs, tmp_path):
    """A module imported by its name caches its machine code in __pycache__; the next
    process loads it; a process importing the same file under another name (numba's
    cache names the module) warns and compiles again; where no cache directory can be
    written the module still imports and computes (uncached)."""
    numpy_module, _, joints, d = pairs("3-RRR")
    np.save(tmp_path / "joints.npy", joints)
    reference = numpy_module.identification_matrix(joints)
    path = tmp_path / "cached" / "rrr.py"
    path.parent.mkdir()
    path.write_text((d / "3_RRR_numba.py").read_text(), encoding="utf-8")
    first, G1 = _child(tmp_path, path, "rrr_cached")
    assert first["cached"] and first["misses"] >= 1 and first["hits"] == 0 and not first["warnings"]
    assert list(path.parent.glob("__pycache__/rrr._nb_identification-*.nbi"))
    second, G2 = _child(tmp_path, path, "rrr_cached")
    assert second["hits"] >= 1 and second["misses"] == 0 and not second["warnings"]
    renamed, G3 = _child(tmp_path, path, "rrr_renamed")
    assert any("could not load its cache" in w for w in renamed["warnings"]) and not renamed["cached"]
    assert renamed["options"] == first["options"]  # recompiled with each function's own options
    # no writable cache directory: __pycache__ is a file and the in-tree locator the only one
    blocked = tmp_path / "blocked" / "rrr.py"
    blocked.parent.mkdir()
    blocked.write_text(path.read_text(), encoding="utf-8")
    (blocked.parent / "__pycache__").write_text("not a directory")
    uncached, G4 = _child(tmp_path, blocked, "rrr_blocked", env={"NUMBA_CACHE_LOCATOR_CLASSES": "InTreeCacheLocator"})
    assert not uncached["warnings"]
    for G in (G1, G2, G3, G4):
        assert np.max(np.abs(G - reference)) <= 1e-12 * np.max(np.abs(reference))


def test_cli_backend(tmp_path, capsys):
    out = tmp_path / "rps.py"
    assert main(["emit", "3-RPS", "--backend", "numba", "-o", str(out)]) == 0
    assert "# backend: numba" in out.read_text()
    capsys.readouterr()
    with pytest.raises(SystemExit) as info:
        main(["emit", "3-RPS", "--backend", "cuda", "-o", str(tmp_path / "x.py")])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--backend: invalid choice: 'cuda'" in err
    assert main(["emit", str(ROOT / "examples" / "ur5_serial.toml"), "--backend", "numba",
                 "-o", str(tmp_path / "ur5.py")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--backend numba is for mechanisms" in err


def test_vectorized_sincos_is_libm_to_one_ulp_of_one(pairs):
    """_nb_sincos (the kernels' cos and sin, by blocks of _NB_LANES) against numpy's
    (libm): uniform angles, multiples of pi/2 and angles next to them, |x| up to
    _NB_TRIG_MAX and beyond (there libm itself, bitwise), +-0 and a subnormal."""
    _, module, _, _ = pairs("3-RPS")
    lanes = module._NB_LANES
    rng = np.random.default_rng(7)
    k = rng.integers(-60_000, 60_000, 4000)
    x = np.concatenate([
        rng.uniform(-10.0, 10.0, 20_000), rng.uniform(-module._NB_TRIG_MAX, module._NB_TRIG_MAX, 20_000),
        k * (np.pi / 2), k * (np.pi / 2) + rng.normal(0.0, 1e-9, k.size),
        [0.0, -0.0, np.pi / 4, -np.pi / 4, 5e-310, module._NB_TRIG_MAX, -module._NB_TRIG_MAX],
        np.nextafter(module._NB_TRIG_MAX, np.inf) * np.array([1.0, -1.0]), [1e6, -3e9, 1e12, 2e15],
    ])
    x = np.concatenate([x, np.zeros(-x.size % lanes)])
    c, s = np.empty_like(x), np.empty_like(x)
    for start in range(0, x.size, lanes):
        module._nb_sincos(x[start:start + lanes], c[start:start + lanes], s[start:start + lanes], lanes)
    assert np.max(np.abs(c - np.cos(x))) <= np.spacing(1.0)
    assert np.max(np.abs(s - np.sin(x))) <= np.spacing(1.0)
    beyond = np.abs(x) > module._NB_TRIG_MAX
    assert beyond.sum() == 6
    np.testing.assert_array_equal(c[beyond], np.cos(x[beyond]))
    np.testing.assert_array_equal(s[beyond], np.sin(x[beyond]))


@pytest.mark.parametrize("count", [1, 15, 17, 531])
def test_partial_lane_blocks_and_large_angles(pairs, count):
    """B not a multiple of _NB_LANES (the last block's lanes beyond B are not written),
    and revolute joints turned by many full turns (|q| beyond _NB_TRIG_MAX in some
    lanes of a block: libm there, the vectorized sincos in the others): the numpy
    module's G on the same joints, to 1e-12 of max |G|."""
    numpy_module, numba_module, joints, _ = pairs("6-UPS")
    q = np.tile(joints, (count // joints.shape[0] + 1, 1))[:count].copy()
    revolute = [c for c in range(q.shape[1]) if c not in numpy_module._ACTUATED_COLUMNS]
    turned = q.copy()
    turned[::3, revolute[0]] += 2 * np.pi * 40_000  # |q| > _NB_TRIG_MAX = 1e5 in every third configuration
    for joints_ in (q, turned):
        reference = numpy_module.identification_matrix(joints_)
        out = np.full((count + 1, 6, len(numpy_module.PARAMETERS)), -7.0)
        numba_module.identification_matrix(joints_, out=out[:count])
        assert np.max(np.abs(out[:count] - reference)) <= 1e-12 * np.max(np.abs(reference))
        assert np.all(out[count] == -7.0)
