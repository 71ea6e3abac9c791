"""Shared pytest set-up: local-only DDS (shared memory, unique domain) and ament lookups."""

import os
import sys

import pytest

# Every process of the test run talks over shared memory only, on a domain of its own.
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
from maptr_ros.ros_process import local_dds_env

_DOMAIN = 10 + (os.getpid() % 180)
os.environ.update(local_dds_env(_DOMAIN))

# Small tensor ops on 2 shared cores run far faster single-threaded (the node and the publisher
# processes of the ROS tests compete for the same cores).
import torch  # noqa: E402

torch.set_num_threads(1)


@pytest.fixture
def ros_env():
    """Environment dict for child ROS processes of one test: same SHM profile, a fresh domain."""
    import random

    return local_dds_env(random.randrange(10, 200))


@pytest.fixture(scope="session")
def model_file(tmp_path_factory):
    """A real tiny model file with seeded random weights (node, replay and benchmark plumbing
    does not need the trained weights)."""
    from ros_procs.model_file import write_random_model

    path = tmp_path_factory.mktemp("model") / "tiny_random.pt"
    write_random_model(path)
    return path


@pytest.fixture
def procs(ros_env, tmp_path):
    """The node and helper processes of one test (:class:`maptr_ros.testing.launch.RosProcesses`,
    logs and records in ``tmp_path``), stopped after it."""
    from maptr_ros.testing.launch import RosProcesses

    p = RosProcesses(ros_env, tmp_path)
    yield p
    p.close()
