"""fivebar_sim on its own (colcon test): package.xml declares what the package imports; the plant,
built from the installed nominal parameter file, moves only under torque and stays on its loop."""
import math
from pathlib import Path

import pytest

from fivebar_msgs_py.dependencies import dependency_problems
from fivebar_sim.kinematics import FiveBarKinematics
from fivebar_sim.parameters import load_parameters
from fivebar_sim.plant import FiveBarPlant

PACKAGE = Path(__file__).resolve().parents[1]
START_M = (0.03, 0.12)  # a point of the paper's workspace, away from both singularity types


def test_package_xml_declares_every_import():
    problems = dependency_problems(PACKAGE)
    assert not problems, "\n".join(problems)


def test_plant_rests_without_torque_and_follows_the_loop_under_torque():
    params = load_parameters()  # the nominal file shipped in the package
    plant = FiveBarPlant(params, START_M, control_period_s=1e-3)
    for _ in range(50):
        plant.step((0.0, 0.0))
    rest = plant.truth()
    assert rest.platform_position == pytest.approx(START_M, abs=1e-12)  # the robot is horizontal: no gravity load
    assert max(map(abs, rest.joint_velocity)) < 1e-12

    for _ in range(50):
        plant.step((0.1, 0.0))  # [N m] on q11 only
    moved = plant.truth()
    assert moved.joint_velocity[0] > 0.0  # the driven joint turns the way it is pushed
    # closed-chain dynamics (Pinocchio) and closed-form kinematics agree on where the platform is
    kin = FiveBarKinematics(params)
    fk = kin.forward_kinematics(moved.joint_position[0], moved.joint_position[1], moved.assembly_mode)
    assert fk == pytest.approx(moved.platform_position, abs=1e-9)
    assert math.dist(moved.platform_position, START_M) > 1e-4  # [m]: the platform did move
