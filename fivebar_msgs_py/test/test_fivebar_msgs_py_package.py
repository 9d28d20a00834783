"""fivebar_msgs_py on its own (colcon test): package.xml declares what the package imports; the
numpy <-> message conversions keep the cell's contract."""
import math
from pathlib import Path

import numpy as np
import pytest

from fivebar_msgs_py.convert import MessageError, command_fields, command_msg, joint_state_arrays, joint_state_msg
from fivebar_msgs_py.dependencies import dependency_problems
from fivebar_msgs_py.layout import JOINT_NAMES

PACKAGE = Path(__file__).resolve().parents[1]


def test_package_xml_declares_every_import():
    problems = dependency_problems(PACKAGE)
    assert not problems, "\n".join(problems)


def test_joint_states_round_trip_in_any_name_order():
    position, velocity = np.arange(5) * 0.1, np.arange(5) * -0.2
    msg = joint_state_msg(1_234_000_000, position, velocity, (0.5, -0.25))
    order = [4, 2, 0, 3, 1]  # another publisher may list the joints in its own order
    for field in ("name", "position", "velocity", "effort"):
        setattr(msg, field, [list(getattr(msg, field))[i] for i in order])
    stamp, pos, vel, eff = joint_state_arrays(msg)
    assert stamp == 1_234_000_000
    assert list(msg.name) != list(JOINT_NAMES)
    np.testing.assert_array_equal(pos, position)
    np.testing.assert_array_equal(vel, velocity)
    np.testing.assert_array_equal(eff, [0.5, -0.25, 0.0, 0.0, 0.0])


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_a_non_finite_torque_command_is_refused(bad):
    msg = command_msg((bad, 0.0), 7)
    with pytest.raises(MessageError, match="non-finite") as info:
        command_fields(msg.data)
    assert info.value.reason == "non_finite"
    assert command_fields(command_msg((0.5, -0.5), 7).data) == ((0.5, -0.5), 7)
