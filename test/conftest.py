"""Shared pytest set-up: local-only DDS (shared memory, unique domain) and ament lookups.

Domains: the pytest process and every test using ``ros_env`` each hold a ROS_DOMAIN_ID of their
own (``claim_domain``: an exclusive lock per domain, machine-wide), so no two tests, and no two
concurrent test runs, ever share one. ``MAPTR_CV_OPTIMIZED=0`` turns OpenCV's optimised code
paths off in the test process (``cv2.setUseOptimized(False)``; scripts/portability_probe.sh).
"""

import os
import sys

import pytest

# Every process of the test run talks over shared memory only, on a domain of its own.
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
from maptr_ros.ros_process import claim_domain, local_dds_env, release_domain

os.environ.update(local_dds_env(claim_domain()))

if os.environ.get("MAPTR_CV_OPTIMIZED", "1") == "0":
    import cv2

    cv2.setUseOptimized(False)

# Small tensor ops on 2 shared cores run far faster single-threaded (the node and the publisher
# processes of the ROS tests compete for the same cores).
import torch

torch.set_num_threads(1)


@pytest.fixture
def ros_env():
    """Environment dict for child ROS processes of one test: same SHM profile, a domain of its own
    (held until the test's processes are stopped: ``procs`` is torn down first)."""
    domain = claim_domain()
    yield local_dds_env(domain)
    release_domain(domain)


@pytest.fixture(scope="session")
def model_file(tmp_path_factory):
    """A real tiny model file with seeded random weights (node, replay and benchmark plumbing
    does not need the trained weights)."""
    from maptr_ros.testing.model_file import write_random_model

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
