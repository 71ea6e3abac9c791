"""Replays into one long-running map node started in the caller's DDS environment, as the README's
"ROS way" does (the node launched first, ``maptr-replay`` without ``--start-node``): every
recording is scored for itself, a ``--remap`` of the anchor camera's topic still counts its frame
sets, ``--domain-id`` changes the domain only, and a node slower than the replay is told about.
Real processes, real DDS (shared memory), a random-weight tiny model."""

import json
import shutil
import subprocess

import pytest

from maptr_ros.bag import topics as T
from maptr_ros.bag.demo_bag import write_demo_bag
from maptr_ros.bag.io import BagReader
from maptr_ros.bag.score import score_bag
from maptr_ros.ros.diagnostics import diagnostics_to_dict
from maptr_ros.ros_process import claim_domain, local_dds_env, release_domain, shm_profile_path
from maptr_ros.testing.launch import RosProcesses, map_node_params
from maptr_ros.testing.replay_checks import replay_summary, tool
from maptr_ros.vocabulary import DiagKey

pytestmark = [pytest.mark.ros, pytest.mark.slow]

FRAMES = 18  # 1.5 s: a second replay steps back further than the node's 1 s time-jump bound
ANCHOR = "/cam_front/image_raw/compressed"
RENAMED = "/front_camera/image/compressed"


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("bag") / "demo"
    write_demo_bag(path, frames=FRAMES, image_scale=0.1, kind="crossing", progress=False)
    return path


@pytest.fixture(scope="module")
def caller(tmp_path_factory, model_file):
    """(env, domain, processes, another domain) of a node started in the caller's environment: its own copy of
    the shared-memory profile, RMW_IMPLEMENTATION set, the anchor camera remapped to RENAMED."""
    work = tmp_path_factory.mktemp("caller")
    profile = work / "my_profile.xml"
    shutil.copy(shm_profile_path(), profile)
    domain, other = claim_domain(), claim_domain()
    env = local_dds_env(domain) | {
        "FASTRTPS_DEFAULT_PROFILES_FILE": str(profile),
        "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp",
    }
    procs = RosProcesses(env, work)
    procs.start_node(
        *map_node_params(model_file, "image_qos:=reliable"),
        "-r",
        f"{ANCHOR.lstrip('/')}:={RENAMED}",
    )
    procs.wait_for(lambda: "publishing /map/elements" in procs.log("node"), 120, "the node to come up")
    yield env, domain, procs, other
    procs.close()
    release_domain(domain)
    release_domain(other)


def _replay(bag, out, caller, *extra, rate="0.5"):
    """``maptr-replay`` into the running node, from a shell whose ROS_DOMAIN_ID is another one
    (``--domain-id`` names the node's)."""
    env, domain, _, other = caller
    argv = [tool("maptr-replay"), str(bag), "--out", str(out), "--domain-id", str(domain)]
    argv += ["--remap", f"{ANCHOR}:={RENAMED}", "--rate", rate, "--drain", "1", "--no-progress", *extra]
    run = subprocess.run(
        argv, env=dict(env, ROS_DOMAIN_ID=str(other)), capture_output=True, text=True, timeout=180
    )
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    return replay_summary(run), run


def _accounts_for_itself(rec, every_set=True):
    """The recording's accounting counts its own frame sets only; ``every_set``: each set sent is
    an output or counted by the node (at a rate the transport keeps up with)."""
    tim = score_bag(rec)["timing"]
    assert tim["anchor_sets_sent"] == FRAMES
    assert tim["outputs_not_matching"] == 0 and tim["duplicate_outputs"] == 0
    assert tim["node"]["published"] == tim["outputs"] >= 1, tim  # this recording's outputs only
    assert 0 <= tim["unaccounted_sets"] <= FRAMES - tim["outputs"], tim
    if every_set:
        assert tim["unaccounted_sets"] == 0, tim
    return tim


def test_two_replays_into_one_node_each_scored_for_itself(bag, caller, tmp_path):
    procs = caller[2]
    for i in (1, 2):
        rec = tmp_path / f"rec{i}"
        summary, _ = _replay(bag, rec, caller)
        # the anchor camera arrives on the renamed topic: its sets are counted
        assert summary["anchor_sets_published"] == FRAMES
        custom = BagReader(rec).custom_data
        assert custom["maptr.anchor_topic"] == RENAMED
        assert json.loads(custom["maptr.camera_topics"])["cam_front"] == RENAMED
        tim = _accounts_for_itself(rec)
        assert tim["latency_ms"]["count"] == tim["outputs"]
    assert procs.procs["node"].poll() is None  # the same node served both


def test_domain_id_keeps_the_callers_dds_settings(bag, caller, tmp_path):
    env, domain, _, _ = caller
    rec = tmp_path / "rec"
    _replay(bag, rec, caller)
    dds = json.loads(BagReader(rec).custom_data["maptr.dds"])
    assert dds == {
        "ROS_DOMAIN_ID": str(domain),
        "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp",
        "FASTRTPS_DEFAULT_PROFILES_FILE": env["FASTRTPS_DEFAULT_PROFILES_FILE"],
        "ROS_AUTOMATIC_DISCOVERY_RANGE": env["ROS_AUTOMATIC_DISCOVERY_RANGE"],
    }


def test_demo_bag_odom_frame_turns_motion_compensation_on(bag, caller, tmp_path):
    """The demo bag carries map -> odom -> base_link: the node's default fixed_frame (odom) is on
    tf, so no "motion compensation off" warning and the diagnostics say it is on."""
    procs = caller[2]
    rec = tmp_path / "rec"
    _replay(bag, rec, caller)
    assert "motion compensation" not in procs.log("node")
    last = [m.decode() for m in BagReader(rec).messages([T.DIAGNOSTICS])][-1]
    values = {k: v for status in diagnostics_to_dict(last).values() for k, v in status.items()}
    assert values[DiagKey.MOTION_COMPENSATION] == "on (through odom)"


def test_a_replay_too_fast_for_the_node_names_a_rate(bag, caller, tmp_path):
    """At 20x real time (one frame set every 4 ms) no CPU node keeps up: the replay says how long
    the node takes per set and names a slower rate (images the transport itself dropped at that
    rate are not the node's to count)."""
    rec = tmp_path / "rec"
    summary, run = _replay(bag, rec, caller, rate="20")
    assert summary["outputs"] < FRAMES
    assert summary["node_ms_per_set"] > summary["ms_between_sets"] > 0
    assert 0 < summary["suggested_rate"] < 20
    note = [line for line in run.stderr.splitlines() if line.startswith("NOTE:")]
    assert note and f"--rate {summary['suggested_rate']}" in note[0], run.stderr
    _accounts_for_itself(rec, every_set=False)
