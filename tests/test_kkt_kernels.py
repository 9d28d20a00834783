"""The compiled KKT plant (fivebar_sim.kkt_kernels, numba) against the same arithmetic run by Python.

Held bit for bit: the compiled period equals the generic Python period (dynamics.rk4_step, projection,
acceleration) and the whole plant equals the uncompiled fallback that runs when numba is missing.
The KKT formulation itself is held against Pinocchio in tests/test_dynamics.py."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from fivebar_sim import kkt_kernels
from fivebar_sim.dynamics import FiveBarDynamicsBase, RedundantKKTFiveBar
from fivebar_sim.kinematics import assembly_mode
from fivebar_sim.parameters import load_parameters

pytest.importorskip("numba")

#: a driven plant through the Type 2 locus, with Coulomb and unmodelled friction (every term of eq. 37)
DRIVEN_PLANT = """
import json, math, sys, warnings
warnings.simplefilter("always")
with warnings.catch_warnings(record=True) as caught:
    from fivebar_sim import kkt_kernels
    from fivebar_sim.parameters import load_parameters
    from fivebar_sim.plant import FiveBarPlant
params = load_parameters(overrides={"dynamics": {"unmodelled_viscous_friction_Nms_per_rad": [0.01, 0.02],
                                                 "unmodelled_coulomb_friction_Nm": [0.02, 0.01]}})
plant = FiveBarPlant(params, (0.0, 0.095), backend="kkt", start_velocity_mps=(0.0, -0.5))
modes = set()
for k in range(300):
    plant.step((0.3 * math.sin(0.01 * k), -0.2 * math.cos(0.013 * k)))
    truth = plant.truth()
    modes.add(truth.assembly_mode)
values = [*truth.joint_position, *truth.joint_velocity, *truth.platform_position, *truth.platform_acceleration]
json.dump({"compiled": kkt_kernels.COMPILED, "file": kkt_kernels.__file__, "modes": sorted(modes), "state": [v.hex() for v in values],
           "warnings": [str(w.message) for w in caught if "numba" in str(w.message)]}, sys.stdout)
"""


def run_driven_plant(without_numba: bool, env=None) -> dict:
    prefix = 'import sys; sys.modules["numba"] = None\n' if without_numba else ""
    out = subprocess.run([sys.executable, "-c", prefix + DRIVEN_PLANT], capture_output=True, text=True,
                         timeout=120, env=env, check=True)
    return json.loads(out.stdout)


def test_compiled_plant_equals_the_uncompiled_fallback_bit_for_bit_through_a_crossing():
    compiled, fallback = run_driven_plant(False), run_driven_plant(True)
    assert compiled["compiled"] and not fallback["compiled"]
    assert len(compiled["modes"]) == 2           # the run crossed the Type 2 locus
    assert compiled["state"] == fallback["state"]
    assert compiled["warnings"] == [] and len(fallback["warnings"]) == 1


def test_compiled_period_is_the_generic_python_period_bit_for_bit():
    """RK4 substeps, projection and end acceleration in one compiled call == dynamics.rk4_step & co."""
    dyn = RedundantKKTFiveBar(load_parameters())
    y = dyn.state_from_platform(0.0, 0.095, 0.0, -0.5)
    modes = set()
    for k in range(200):
        tau = (0.05 * k / 200.0, -0.04)
        compiled = dyn.advance(y, tau, 5e-4, 2)
        assert compiled == FiveBarDynamicsBase.advance(dyn, y, tau, 5e-4, 2)
        y = compiled[0]
        modes.add(assembly_mode(dyn.joints(y, compiled[1])[0][4]))
    assert len(modes) == 2


def test_cache_follows_edits_of_the_formulas_it_compiles_and_falls_back_to_tmpdir(tmp_path):
    """A copy of fivebar_sim whose __pycache__ cannot be created (as in a read-only install) caches under
    TMPDIR; after an edit of the friction formula (in parameters.py, not in kkt_kernels.py) the compiled
    plant follows the edit instead of loading stale kernels."""
    package = tmp_path / "pkg" / "fivebar_sim"
    shutil.copytree(Path(kkt_kernels.__file__).parent, package, ignore=shutil.ignore_patterns("__pycache__"))
    (package / "__pycache__").write_text("not a directory")
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env |= {"PYTHONPATH": str(package.parent), "TMPDIR": str(tmp_path)}
    before = run_driven_plant(False, env)
    assert before["file"].startswith(str(package))
    cached = list((tmp_path / os.path.basename(kkt_kernels.FALLBACK_CACHE_DIR)).rglob("*.nbi"))
    assert any("kkt_kernels.period" in p.name for p in cached)
    parameters = package / "parameters.py"
    source = parameters.read_text()
    assert source.count("coulomb_Nm * math.tanh") == 1
    parameters.write_text(source.replace("coulomb_Nm * math.tanh", "2.0 * coulomb_Nm * math.tanh"))
    after = run_driven_plant(False, env)
    assert after["state"] != before["state"]
    assert after["state"] == run_driven_plant(True, env)["state"]


def kernel_signatures_around(kernel: str, build: str) -> list[int]:
    """Compiled signatures of kkt_kernels.<kernel> before and after ``build`` (a statement), in a fresh
    interpreter (no kernel loaded yet)."""
    code = ("import json; from fivebar_sim import kkt_kernels; from fivebar_sim.parameters import load_parameters\n"
            "from fivebar_sim.plant import FiveBarPlant; from fivebar_control.estimator import StateEstimator\n"
            f"before = len(kkt_kernels.{kernel}.signatures)\n{build}\n"
            f"print(json.dumps([before, len(kkt_kernels.{kernel}.signatures)]))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    return json.loads(out.stdout)


def test_a_new_plant_has_its_period_kernel_ready_before_its_first_step():
    """FiveBarPlant loads (or compiles) the compiled period when it is built: with a cold cache the
    compile took ~0.9 s, which in a real-time run landed in a period (867 periods missed at once)."""
    assert kernel_signatures_around("period", "FiveBarPlant(load_parameters(), (0.0, 0.15), backend='kkt')") == [0, 1]


def test_a_new_state_estimator_has_the_projection_of_its_update_loaded():
    """StateEstimator loads its compiled kernels when it is built: the projection of its update, loaded at
    the first step, took ~7 ms of the first real-time period with the estimator (measured)."""
    assert kernel_signatures_around("project", "StateEstimator(load_parameters(), (0.0, 0.15))") == [0, 1]
