"""Shared test setup: make test/ importable and give each test its own DDS domain."""

import itertools
import os
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

import baxter_ctc  # noqa: F401  (first: it pins BLAS to one thread before any test imports numpy)
from baxter_ctc.launch.processes import DDS_PROFILE

TEST_DIR = Path(__file__).resolve().parent
if str(TEST_DIR) not in sys.path:
    # Lets tests do `from interfaces import build_baxter_core_msgs` without
    # making test/ a package (which find_packages would then have to exclude).
    sys.path.insert(0, str(TEST_DIR))

_DOMAIN_FIRST = 100
_DOMAIN_COUNT = 101  # 100..200: clear of the default 0 and of other projects
# Mixing in the pid keeps two pytest runs on one machine (a developer's and
# CI's, say) on different domains most of the time, while the counter keeps
# every test of one run on its own domain.
_domain_counter: Iterator[int] = itertools.count((os.getpid() * 37) % _DOMAIN_COUNT)


@pytest.fixture
def ros_env() -> dict[str, str]:
    """Environment for ROS subprocesses: a fresh domain, discovery on loopback only.

    Without this, nodes from parallel tests (or another run) would discover
    each other and cross-talk on the same topics.
    """
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(_DOMAIN_FIRST + next(_domain_counter) % _DOMAIN_COUNT)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_LOCALHOST_ONLY", None)  # deprecated; conflicts with the range above
    env.pop("ROS_STATIC_PEERS", None)
    # the nodes' Fast DDS discovery defaults, as `baxter-ctc launch` sets them (config/fastdds.xml)
    env.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(DDS_PROFILE))
    return env
