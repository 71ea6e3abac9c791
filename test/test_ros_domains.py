"""ROS_DOMAIN_ID allocation (``claim_domain``): exclusive across processes, freed on release and
when the holder ends."""

import subprocess
import sys

from maptr_ros.ros_process import DOMAIN_RANGE, claim_domain, local_dds_env, release_domain

HOLD = """
import sys
from maptr_ros.ros_process import claim_domain
print(claim_domain(), flush=True)
sys.stdin.readline()
"""


def test_concurrent_processes_never_share_a_domain():
    holders = [
        subprocess.Popen(
            [sys.executable, "-c", HOLD], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )
        for _ in range(3)
    ]
    try:
        theirs = [int(p.stdout.readline()) for p in holders]
        mine = [claim_domain() for _ in range(3)]
        everyone = theirs + mine
        assert len(set(everyone)) == 6 and all(DOMAIN_RANGE[0] <= d < DOMAIN_RANGE[1] for d in everyone)
        env = local_dds_env()  # claims one more
        assert int(env["ROS_DOMAIN_ID"]) not in everyone
        release_domain(int(env["ROS_DOMAIN_ID"]))
    finally:
        for p in holders:
            p.communicate("\n", timeout=30)
    for d in mine:
        release_domain(d)
    # the holders ended: their domains are free again (a fresh process can take all of them)
    probe = f"""
import fcntl, os
from maptr_ros.ros_process import _DOMAIN_LOCKS
for d in {theirs}:
    fd = os.open(_DOMAIN_LOCKS / f"{{d}}.lock", os.O_RDWR)
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
print("free")
"""
    assert (
        subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True).stdout.strip() == "free"
    )
