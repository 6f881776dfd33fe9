import importlib.util
import os

# single-threaded BLAS: small SVDs are faster and timings steadier on 2 cores
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

# a piped run prints progress once it has taken 2 s; on a loaded test machine that
# would make stderr depend on timing, so tests only see progress where they ask for it
# (test_trust.py sets SYMCAL_PROGRESS_AFTER=0 and tests the default with a fake clock)
os.environ.setdefault("SYMCAL_PROGRESS_AFTER", "3600")

# CI runs are reproducible: hypothesis draws the same examples every time there
# (local runs keep exploring new ones).
if os.environ.get("CI"):
    from hypothesis import settings

    settings.register_profile("ci", derandomize=True, print_blob=True)
    settings.load_profile("ci")


import pytest  # noqa: E402


@pytest.fixture(scope="session")
def numba_pairs(tmp_path_factory):
    """``get(name)`` -> (numpy module, numba module, true_rank result, directory) of a
    mechanism, generated once for test_module_numba.py and test_module_numba_fk.py
    (which skip without numba)."""
    from generated import module_pair

    cache = {}

    def get(name):
        if name not in cache:
            directory = tmp_path_factory.mktemp("numba")
            cache[name] = (*module_pair(name, directory), directory)
        return cache[name]

    return get


@pytest.fixture(scope="session")
def calibrated_3rps_modules(tmp_path_factory):
    """``(numpy module, numba module)`` of ``emit 3-RPS --calibration`` for one simulated calibration
    (``calibrate 3-RPS --simulate``), made and compiled once for test_module_numba.py and
    test_module_numba_fk.py (which skip without numba)."""
    from helpers import load_module

    from symcal.cli.app import main

    d = tmp_path_factory.mktemp("calibrated")
    cal = d / "calibration.json"
    assert main(["calibrate", "3-RPS", "--simulate", "--quiet", "-o", str(cal)]) == 0
    modules = []
    for backend in ("numpy", "numba"):
        out = d / f"machine_{backend}.py"
        assert main(["emit", "3-RPS", "--calibration", str(cal), "--backend", backend, "-o", str(out)]) == 0
        modules.append(load_module(out.read_text(encoding="utf-8"), d / f"calibrated_{backend}.py"))
    return tuple(modules)


@pytest.fixture(scope="session")
def prs_blunder():
    """``(mechanism, instance, truth, measurements)``: 40 simulated poses (seed 2) of the 3-PRS (instance
    seed 0) with a 0.5 mm blunder (50 sigma) on the sixth row (test_calibration_data.py's outlier test and
    test_calibration_fit.py's robust loss)."""
    from symcal.calibration import Measurements, simulate_measurements
    from symcal.model.mechanisms import catalog_mechanism
    from symcal.numeric.build import build_instance

    mech = catalog_mechanism("3-PRS")
    inst = build_instance(mech, seed=0)
    data, truth = simulate_measurements(mech, 40, seed=2, instance=inst)
    pos = data.positions.copy()
    pos[5] += [5e-4, 0, 0]
    return mech, inst, truth, Measurements(data.readings, pos, data.quaternions, "blunder.csv", data.rows)


@pytest.fixture(scope="session")
def robot_data():
    """The robots folder of the example-robot-data package (the test skips without it or yourdfpy)."""
    pytest.importorskip("yourdfpy")
    from symcal.serial.urdf import UrdfError, example_robot_data_path

    try:
        return example_robot_data_path()
    except UrdfError as e:
        pytest.skip(str(e))


@pytest.fixture(scope="session")
def ur5(robot_data):
    """The UR5 of example-robot-data up to its tool0 link (a SerialRobot)."""
    from helpers import UR5

    from symcal.serial.urdf import load_urdf

    return load_urdf(robot_data / UR5[0], UR5[1])


# pytest-xdist (``-n auto`` in pyproject.toml): each test file goes to one worker whole, as
# with --dist loadfile, so a module-scoped fixture (a calibration, a derivation) is built once;
# the two numba test files form one group, so their session fixture compiles each mechanism's
# generated module once per run instead of once per worker; that group, the longest, is handed out first.
_GROUPS = {"tests/emit/test_module_numba.py": "numba", "tests/emit/test_module_numba_fk.py": "numba"}

if importlib.util.find_spec("xdist") is not None:
    def pytest_xdist_make_scheduler(config, log):
        from xdist.scheduler import LoadFileScheduling

        class FileGroups(LoadFileScheduling):
            def _split_scope(self, nodeid):
                path = nodeid.split("::", 1)[0]
                return _GROUPS.get(path, path)

            def _assign_work_unit(self, node):
                # the numba group is the longest unit (its compilations): first, not left to the end
                if "numba" in self.workqueue:
                    self.workqueue.move_to_end("numba", last=False)
                super()._assign_work_unit(node)

        return FileGroups(config, log)
