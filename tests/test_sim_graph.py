"""sim (lockstep), algorithmic teleop and the injector as separate processes over real DDS."""

import itertools

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import TwistStamped

from dart_bringup.launch import NodeProcess
from dart_bringup.probe import SimProbe
from dart_interface import names, qos
from dart_interface.status import TeleopStatus

pytestmark = pytest.mark.graph


@pytest.fixture
def probe(ros_context):
    probe = SimProbe(ros_context)
    yield probe
    probe.destroy()


def test_expert_solves_episodes_through_the_graph(domain, probe, tmp_path):
    width, height = 96, 72
    sim_params = {"seed": 100, "image_width": width, "image_height": height, "autostart": False,
                  "horizon": 250}  # fmt: skip
    nodes = [
        NodeProcess("hsr_sim", "sim", sim_params, domain=domain, log_dir=tmp_path),
        NodeProcess(  # the expert inside the limits, as the paper profile runs it
            "dart_teleop",
            "teleop",
            {"source": "algorithmic", "top_speed": 0.12},
            domain=domain,
            log_dir=tmp_path,
        ),
        NodeProcess("dart_teleop", "injector", {"mode": "none"}, domain=domain, log_dir=tmp_path),
    ]
    teleop = {}  # its latest status
    probe.subscribe(DiagnosticStatus, names.TELEOP_STATUS,
                    lambda msg: teleop.update(status=TeleopStatus.from_msg(msg)),
                    qos.LATCHED_QOS)  # fmt: skip
    try:
        # The teleop's label writer matched with the injector and the probe, seen from its own
        # side (its status's listeners): the probe's side alone once let 7 labels miss it
        # under two busy loops.
        # 60 s: a loaded suite once took 13 s to start the sim alone, and 30 s ran out.
        ready = {
            "the teleop's status": lambda: "status" in teleop,
            "its label writer matched twice": lambda: (
                "status" in teleop and teleop["status"].listeners >= 2
            ),
            "2 label readers": lambda: probe.node.count_subscribers("dart/supervisor/cmd_vel") >= 2,
            "2 hsr/cmd_vel readers": lambda: probe.node.count_subscribers("hsr/cmd_vel") >= 2,
            "an hsr/objects reader": lambda: probe.node.count_subscribers("hsr/objects") >= 1,
            "the probe hears the camera and the labels": lambda: probe.hears(
                "hsr/head_camera/image_raw", "dart/supervisor/cmd_vel"
            ),
            "the probe hears hsr/cmd_vel": lambda: probe.hears("hsr/cmd_vel"),
        }
        unmet = lambda: [what for what, met in ready.items() if not met()]  # noqa: E731
        assert probe.spin_until(lambda: not unmet(), 60), (unmet(), [n.log() for n in nodes])
        for episode, seed in enumerate((100, 101, 102)):
            assert probe.reset() == f"episode {episode} seed {seed}"
            status = probe.wait_episode_done(episode)
            assert status["success"] == "true", status
            assert status["goal_visible"] == "true" and status["path_clear"] == "true"
            assert status["seed"] == str(seed)
        assert all(n.alive() for n in nodes)
    finally:
        codes = [n.stop() for n in nodes]
    assert codes == [0, 0, 0], [n.log() for n in nodes]

    stamps = sorted(probe.images)
    assert len(stamps) > 30
    assert {img[:3] for img in probe.images.values()} == {(height, width, "rgb8")}
    assert {len(img[3]) for img in probe.images.values()} == {height * width * 3}
    frames = [np.frombuffer(probe.images[s][3], np.uint8) for s in stamps]
    changed = [not np.array_equal(a, b) for a, b in itertools.pairwise(frames)]
    assert np.mean(changed) > 0.9  # the robot moves: consecutive frames differ
    # Lockstep: every observation but the last of each episode got a label and a command,
    # stamped like the image; /clock went forward only. Counted from the first command the
    # probe heard: the injector's writer may match the probe's reader a few steps late
    # (discovery is matched from each side on its own).
    answered = [s for s in stamps if s in probe.commands]
    heard = [s for s in stamps if s >= min(probe.commands)]
    assert len(heard) >= len(stamps) - 10, (len(heard), len(stamps))
    assert len(answered) >= len(heard) - 3
    # Each stream counted from its own first message: the teleop's and the sim's writers may
    # match the probe's readers a step or two late too (under load the stamp-0 label was
    # once missed while its command came).
    first_label, first_image = min(probe.labels), min(stamps)
    early = [s for s in probe.commands if s < first_label] + [
        s for s in probe.labels if s < first_image
    ]
    assert len(early) <= 3, early
    assert {s for s in probe.commands if s >= first_label} <= set(probe.labels)
    assert {s for s in probe.labels if s >= first_image} <= set(stamps)
    for s in answered:
        np.testing.assert_allclose(probe.commands[s], probe.labels[s])  # mode none
    assert np.all(np.diff(probe.clock) >= 0) and probe.clock[-1] > probe.clock[0]
    # top_speed reached the expert: its forward speed tops out at 0.12 (a little more while
    # the base turns toward the shelf, the arm's lever), not at the 0.2 limit.
    vx = np.abs([label[0] for label in probe.labels.values()])
    assert 0.11 < vx.max() <= 0.12 * 1.05, vx.max()


def test_real_time_mode_stops_the_base_after_the_watchdog(domain, probe, tmp_path):
    params = {"lockstep": False, "control_rate_hz": 20.0, "watchdog_timeout": 0.3, "seed": 5}
    with NodeProcess("hsr_sim", "sim", params, domain=domain, log_dir=tmp_path) as sim:
        pub = probe.node.create_publisher(TwistStamped, "hsr/cmd_vel", 10)
        assert probe.spin_until(lambda: pub.get_subscription_count() > 0 and probe.joints, 30)
        command = TwistStamped()
        command.twist.linear.x = -0.1  # back away from the shelf
        start = max(probe.joints.items())[1]["base_x"]
        for _ in range(20):  # 1 s of commands at 20 Hz
            pub.publish(command)
            probe.spin_for(0.05)
        # It drives while commanded: over the whole second (in a loaded run the last 5
        # states alone moved 4 mm, where 0.1 m/s gives 20 mm over their 0.2 s, computed, not
        # measured: why is not known).
        assert max(probe.joints.items())[1]["base_x"] < start - 0.01
        probe.spin_for(1.0)  # no commands: the watchdog zeroes the command after 0.3 s
        before = len(probe.joints)
        # The sim keeps stepping in real time: 5 more states (in 0.25 s at 20 Hz; waited for,
        # since a loaded machine can hold the sim back for half a second).
        assert probe.spin_until(lambda: len(probe.joints) >= before + 5, 30)
        rest = [j["base_x"] for _, j in sorted(probe.joints.items())[before:]]
        assert max(rest) - min(rest) < 1e-3
        assert "no command within watchdog_timeout" in sim.log()
    assert sim.returncode == 0, sim.log()
