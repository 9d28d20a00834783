"""Speed of the ROS-free core: control cycle, plant step, raw Pinocchio call, paper scenario vs real time.

Run: .venv/bin/python bench/bench_core.py   (figures are medians over several repeats; nothing is asserted)
"""
import os

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", "62")

import statistics  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402

from fivebar_control.headless import make_controller, run_scenario  # noqa: E402
from fivebar_control.scenario import load_scenario  # noqa: E402
from fivebar_sim.dynamics import PinocchioFiveBar  # noqa: E402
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


def bench_paper_real_time(scenario, repeats: int = REPEATS) -> tuple[float, float]:
    """(median wall time [s], simulated time / wall time) of the paper scenario, default settings."""
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run_scenario(scenario)
        walls.append(time.perf_counter() - t0)
    wall = statistics.median(walls)
    return wall, scenario.duration_s / wall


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
    wall, factor = bench_paper_real_time(scenario)
    print(f"  paper scenario ({scenario.duration_s:.2f} s simulated, period {scenario.control_period_s * 1e3:g} ms, "
          f"substeps {scenario.substeps}, {scenario.backend}): {wall:.3f} s wall = {factor:.1f}x real time")


if __name__ == "__main__":
    main()
