"""Test-wide settings: DDS stays on this machine, on a private domain; the ament index is the venv."""
import os
import sys

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
# a private domain per test run (0 is everybody's default); 1..100 keeps ports in the valid range
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
# Fast DDS transports on loopback and shared memory only (before any participant exists)
from fivebar_msgs_py.dds import profile_environment  # noqa: E402  (pure Python, no ROS import)
os.environ.update(profile_environment())


import pytest  # noqa: E402  (after the environment is set)


@pytest.fixture
def ctx():
    """A private rclpy Context, shut down after the test."""
    import rclpy
    from rclpy.context import Context
    c = Context()
    rclpy.init(context=c)
    yield c
    rclpy.try_shutdown(context=c)
