"""The cell's Fast DDS profile, ``loopback.xml``: shared memory and UDPv4 on 127.0.0.1 only, the built-in
transports off. Pure Python (no ROS import): the cell, the tests and the Makefile point Fast DDS at it
before any participant exists."""
from __future__ import annotations

import os
from pathlib import Path

PROFILE = Path(__file__).with_name("loopback.xml")
#: Fast DDS 2.x reads the first, 3.x the second.
PROFILE_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def profile_environment(env: dict[str, str] | None = None) -> dict[str, str]:
    """The profile variables for ``env`` (default os.environ): a profile the user already set is kept."""
    env = os.environ if env is None else env
    return {name: env.get(name) or str(PROFILE) for name in PROFILE_VARIABLES}
