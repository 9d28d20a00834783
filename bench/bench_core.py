"""Speed of the ROS-free core: control cycle, plant step, raw Pinocchio call, where a headless period's
time goes, the paper scenario vs real time with each dynamics backend (kkt compiled by numba and, in a
subprocess with NUMBA_DISABLE_JIT=1, the same functions uncompiled), and the compiled plant's
first-compile cost in fresh processes.

Run: .venv/bin/python bench/bench_core.py   (figures are medians over several repeats; nothing is asserted;
the machine's load moves them: compare rows of one run)
"""
import os

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", "62")

import dataclasses  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

from fivebar_control.headless import make_controller, make_plant, run_scenario, simulate  # noqa: E402
from fivebar_control.scenario import load_scenario  # noqa: E402
from fivebar_sim import kkt_kernels  # noqa: E402
from fivebar_sim.dynamics import BACKENDS, DEFAULT_BACKEND, PinocchioFiveBar  # noqa: E402
from fivebar_sim.plant import FiveBarPlant  # noqa: E402

REPEATS = 5


def median_us(fn, calls: int, repeats: int = REPEATS) -> float:
    """Median over ``repeats`` of the mean time per call [us] of ``fn(calls)``."""
    fn(max(calls // 10, 1))  # warm up
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(calls)
        samples.append((time.perf_counter() - t0) / calls * 1e6)
    return statistics.median(samples)


def bench_control_cycle(scenario) -> float:
    """MultiController.compute (supervisor + CTC + VC) on the sensor samples of a paper run."""
    record = run_scenario(scenario)
    trajectory = scenario.trajectory()
    samples = [(record.joint_position[k], record.joint_velocity[k], trajectory.sample(record.time_s[k]))
               for k in range(len(record))]
    controller = make_controller(scenario)
    n = len(samples)

    def run(calls):
        compute = controller.compute
        for k in range(calls):
            pos, vel, d = samples[k % n]
            compute(pos, vel, d)

    return median_us(run, n)


def bench_plant_step(params, backend: str, substeps: int, steps: int = 2000) -> float:
    def run(calls):
        plant = FiveBarPlant(params, (0.0, 0.13), backend=backend, substeps=substeps, start_velocity_mps=(0.3, -0.2))
        for _ in range(calls):
            plant.step((0.05, -0.08))

    return median_us(run, steps)


def bench_constraint_dynamics(params, calls: int = 20000) -> float:
    dyn = PinocchioFiveBar(params)
    y = dyn.state_from_platform(0.0, 0.13, 0.3, -0.2)
    q, v, tau = np.array(y[:4]), np.array(y[4:]), np.array([0.05, 0.0, -0.08, 0.0])

    def run(n):
        cd, model, data, cms, cds, prox = (pin.constraintDynamics, dyn.model, dyn.data, dyn.constraint_models,
                                           dyn.constraint_datas, dyn.prox)
        for _ in range(n):
            cd(model, data, q, v, tau, cms, cds, prox)

    return median_us(run, calls)


def bench_paper_real_time(scenario, repeats: int = REPEATS) -> tuple[float, float, float]:
    """(median wall time [s], median simulated time / wall time, median simulated time / CPU time of
    this process) of a headless paper run; the CPU figure moves less with the machine's load."""
    walls, cpus = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        run_scenario(scenario)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    wall = statistics.median(walls)
    return wall, scenario.duration_s / wall, scenario.duration_s / statistics.median(cpus)


def bench_period_parts(scenario, repeats: int = REPEATS) -> dict[str, float]:
    """Median time per period [us] of each part of the headless loop (sensors, trajectory, controller,
    recording a row, plant step), timed around each call of one run of the loop."""
    parts = ("sensors (plant.measure)", "trajectory sample", "controller (compute)", "record row",
             "plant step")
    runs = []
    for _ in range(repeats):
        plant, controller, trajectory = make_plant(scenario), make_controller(scenario), scenario.trajectory()
        n = int(round(scenario.duration_s / scenario.control_period_s)) + 1
        rows = np.empty((n, 30))
        spent = [0.0] * len(parts)
        clock = time.perf_counter
        for k in range(n):
            t0 = clock()
            joints, imu = plant.measure()
            t1 = clock()
            desired = trajectory.sample(joints.stamp_s)
            t2 = clock()
            out = controller.compute(joints.position, joints.velocity, desired)
            t3 = clock()
            row = rows[k]
            row[0], row[1:6], row[6:11], row[11:13] = joints.stamp_s, joints.position, joints.velocity, joints.effort
            row[13:15], row[15:18], row[18:20] = out.torque, imu.linear_acceleration, desired.position
            row[20:22], row[22:24], row[24] = desired.velocity, desired.acceleration, out.sigma
            t4 = clock()
            plant.step(out.torque)
            t5 = clock()
            for i, dt in enumerate((t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4)):
                spent[i] += dt
        runs.append([v / n * 1e6 for v in spent])
    return {name: statistics.median(r[i] for r in runs) for i, name in enumerate(parts)}


#: a fresh process: import time of the plant, then the time of its construction and first period (where
#: numba compiles the KKT kernels, or loads them from its cache)
FIRST_PERIOD = """
import time
t0 = time.perf_counter()
from fivebar_sim.parameters import load_parameters
from fivebar_sim.plant import FiveBarPlant
t1 = time.perf_counter()
FiveBarPlant(load_parameters(), (0.0, 0.13), backend="kkt").step((0.05, -0.08))
print(t1 - t0, time.perf_counter() - t1)
"""


def compile_cost() -> str:
    """Import and first-period time of the kkt plant in a fresh process, with an empty numba cache
    (compiles) and again with the cache that run wrote (loads)."""
    rows = []
    with tempfile.TemporaryDirectory() as cache:
        for label in ("empty cache (compiles)", "warm cache (loads)"):
            out = subprocess.run([sys.executable, "-c", FIRST_PERIOD], env={**os.environ, "NUMBA_CACHE_DIR": cache},
                                 capture_output=True, text=True, timeout=300, check=True)
            imported, first = (float(v) for v in out.stdout.split())
            rows.append(f"{label}: import {imported:.2f} s, plant + first period {first:.2f} s")
    return "; ".join(rows)


def paper_line(scenario, backend: str) -> str:
    variant = dataclasses.replace(scenario, backend=backend)
    wall, factor, per_cpu = bench_paper_real_time(variant)
    compiled = backend == "kkt" and kkt_kernels.COMPILED
    tags = [t for t, on in (("compiled" if compiled else "uncompiled", backend == "kkt"),
                            ("dynamics default", backend == DEFAULT_BACKEND),
                            ("paper scenario's", backend == scenario.backend)) if on]
    return (f"paper scenario ({scenario.duration_s:.2f} s simulated, period {scenario.control_period_s * 1e3:g} ms, "
            f"substeps {scenario.substeps}, {backend}{' (' + ', '.join(tags) + ')' if tags else ''}): "
            f"{wall:.3f} s wall = {factor:.1f}x real time ({per_cpu:.1f}x per CPU second)")


def uncompiled_paper_line() -> str:
    """The kkt paper run with the same kernels run by the interpreter (this script, NUMBA_DISABLE_JIT=1)."""
    out = subprocess.run([sys.executable, __file__, "--uncompiled-paper"], env={**os.environ, "NUMBA_DISABLE_JIT": "1"},
                         capture_output=True, text=True, timeout=300, check=True)
    return out.stdout.strip()


def backend_agreement(scenario) -> str:
    """How far the paper run's summary moves between the backends (the accuracy of the fast path)."""
    summaries = {b: simulate(dataclasses.replace(scenario, backend=b))[1] for b in BACKENDS}
    a, b = summaries["pinocchio"], summaries["kkt"]
    same = [k for k in a if a[k] == b[k]]
    moved = {k: (a[k], b[k]) for k in a if a[k] != b[k]}
    text = f"{len(same)} of {len(a)} summary values identical"
    for k, (u, v) in moved.items():
        text += f"\n    {k}: pinocchio {u:.6g}, kkt {v:.6g}"
    return text


def substep_accuracy(scenario, reference_substeps: int = 8) -> str:
    """Encoder readings of the paper run (kkt) with 1 and 2 RK4 substeps against ``reference_substeps``,
    in encoder counts, with each one's speed: how much integration accuracy a substep buys."""
    kkt = dataclasses.replace(scenario, backend="kkt")
    res = scenario.plant_params.encoder_resolution_rad
    ref = run_scenario(dataclasses.replace(kkt, substeps=reference_substeps)).joint_position
    rows = []
    for substeps in (1, 2):
        variant = dataclasses.replace(kkt, substeps=substeps)
        counts = np.max(np.abs(run_scenario(variant).joint_position - ref)) / res
        _, factor, per_cpu = bench_paper_real_time(variant, repeats=3)
        rows.append(f"substeps {substeps}: readings within {counts:.0f} count(s) of substeps {reference_substeps}, "
                    f"{factor:.1f}x real time ({per_cpu:.1f}x per CPU second)")
    return "; ".join(rows)


def main() -> None:
    scenario = load_scenario("paper")
    params = scenario.plant_params
    print(f"bench_core: median of {REPEATS} repeats")
    print(f"  control cycle (MultiController.compute)      {bench_control_cycle(scenario):8.1f} us")
    for backend in ("pinocchio", "kkt"):
        for substeps in (1, 2):
            us = bench_plant_step(params, backend, substeps)
            print(f"  plant step {backend:<9} substeps={substeps}           {us:8.1f} us")
    print(f"  raw pinocchio constraintDynamics call        {bench_constraint_dynamics(params):8.2f} us")
    for backend in BACKENDS:
        print(f"  {paper_line(scenario, backend)}")
        parts = bench_period_parts(dataclasses.replace(scenario, backend=backend))
        print("    per period: " + ", ".join(f"{name} {us:.1f} us" for name, us in parts.items()))
    print(f"  {uncompiled_paper_line()}")
    print(f"  kkt first compile, fresh process: {compile_cost()}")
    print(f"  paper scenario, kkt vs pinocchio: {backend_agreement(scenario)}")
    print(f"  paper scenario, kkt: {substep_accuracy(scenario)}")


if __name__ == "__main__":
    if sys.argv[1:] == ["--uncompiled-paper"]:
        print(paper_line(load_scenario("paper"), "kkt"))
    else:
        main()
