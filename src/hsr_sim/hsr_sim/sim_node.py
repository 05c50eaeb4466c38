"""The sim node: serves the MuJoCo HSR world over ROS, per the interface contract.

  pub  /clock                        sim time (this node is the clock; it runs on wall time)
  pub  hsr/head_camera/image_raw     rgb8, stamped with the observation's sim time
  pub  hsr/head_camera/camera_info
  pub  hsr/joint_states              base_x, base_y, base_theta and the held arm/head joints
  pub  hsr/objects                   PoseArray in `world`, goal first (param object_names)
  pub  hsr/episode                   DiagnosticStatus, latched: episode, seed, step, done, ...
  pub  hsr/episode_end               DiagnosticStatus: each ended episode's final status, once
                                     (keep-last 100, transient-local: no reader misses one)
  sub  hsr/cmd_vel                   TwistStamped [vx, vy, wz] in the base frame
  sub  dart/supervisor/cmd_vel       TwistStamped, only with lockstep_labels:=true (stamps only)
  srv  hsr/reset                     Trigger: start the next episode (the reply names its seed)

lockstep:=true  publish observation k, wait for the command stamped k, step, publish k+1.
                With lockstep_labels:=true also for the label stamped k on
                dart/supervisor/cmd_vel (its value is not used): in an evaluation the policy
                drives and a labeller labels the same states; without the wait a loaded
                labeller skipped states, so the robot loss depended on the load.
lockstep:=false step at control_rate_hz on wall time with the latest command; a zero command
                after watchdog_timeout seconds without a new one. A command stamped more
                than watchdog_timeout of sim time before the latest observation is stale
                and ignored (counted, logged): a stalled sender's backlog (an injector that
                did not run for a while forwards every label it had queued) would move the
                base on what the supervisor asked seconds ago. An unstamped command (0, as
                `ros2 topic pub` sends; also the stamp of episode 0's first observation) is
                taken as it comes.

The watchdog in both modes: once no command came for watchdog_timeout seconds (a teleop or
injector killed, a graph not connected), hsr/episode says so: level WARN (else OK) and a
message naming hsr/cmd_vel and what the base does (else running, success, ...); the log warns
once (in real time: when it stops a moving base). In real time the base is commanded to
zero; in lockstep it is still (lockstep never steps without the command of the observation
it waits for): the observation, republished every RESEND_PERIOD for a late or restarted
node, carries the flag. A command clears it. A real-time sim that no command has reached
yet is idle and says nothing.

In lockstep the observation writers (image, camera info, joint states, objects) are reliable
keep-last 100 (qos.LOCKSTEP_QOS): the sim runs ahead of a starved recorder, and a writer
keeps only its last `depth` samples for a reader's NACK, so at 10 an image Fast DDS lost in
shared-memory transport was gone before the reader asked for it again (issue 12). Not
keep-all: a SIGKILLed reader stays matched until its lease ends and a keep-all writer waits on
it until its publish fails (qos.py). Waiting for the acknowledgement of each image instead
(publisher.wait_for_all_acked) costs up to a heartbeat period (3 s) per step: a reader
acknowledges on the writer's heartbeat. Real time stays keep-last 10.

Sim time runs on across episodes, so stamps are unique and /clock never goes back.
With wait_for_subscribers:=N an episode's first observation waits until the camera publisher
has matched N subscriptions on its own side (wait_for_state_subscribers: the joint_states and
objects publishers, which an algorithmic supervisor labels from): DDS matches a reader and a
writer each on its own, so a recorder that reports the sim's publishers matched may still miss
what the sim sends before the sim has matched it.
"""

import math
import sys
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import Pose, PoseArray, TwistStamped
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_srvs.srv import Trigger

from dart_interface import names, qos
from dart_interface.messages import stamp_key, twist_to_action
from dart_interface.node_main import run_node
from dart_interface.params import ParamSpec, declare_parameters
from dart_interface.status import EpisodeStatus, reset_message
from hsr_sim import model as world
from hsr_sim.env import HsrClutterEnv

RESEND_PERIOD = 1.0  # s of wall time: lockstep republishes an unanswered observation
MATCH_TIMEOUT = 10.0  # s of wall time an episode's first observation waits for subscribers

PARAMS = (
    ParamSpec("seed", 0, "seed of the next episode; later ones count up", low=0, high=2**31 - 1),
    ParamSpec("image_width", 128, "head camera image width in pixels", low=16, high=1920,
              read_only=True),
    ParamSpec("image_height", 128, "head camera image height in pixels", low=16, high=1080,
              read_only=True),
    ParamSpec("control_rate_hz", 10.0, "control steps per sim second", low=0.5, high=200.0,
              read_only=True),
    ParamSpec("horizon", 150, "steps after which an episode ends", low=1, high=100_000),
    ParamSpec("lockstep", True, "wait for the command of each observation", read_only=True),
    ParamSpec("lockstep_labels", False,
              "lockstep also waits for the label of each observation on "
              "dart/supervisor/cmd_vel (an evaluation, whose labeller beside the policy must "
              "label every state)", read_only=True),
    ParamSpec("watchdog_timeout", 0.5,
              "real time: seconds without a command before the base is stopped",
              low=0.01, high=10.0),
    ParamSpec("physics_substeps", 20, "physics steps per control step", low=1, high=1000,
              read_only=True),
    ParamSpec("autostart", True, "start the first episode without a reset", read_only=True),
    ParamSpec("wait_for_subscribers", 0,
              "an episode's first observation waits (at most 10 s) until the camera publisher "
              "has matched this many subscriptions itself (a recorder that sees the sim may "
              "not be seen by it yet: DDS matches each side on its own)", low=0, high=1000),
    ParamSpec("wait_for_state_subscribers", 0,
              "the same wait for the joint_states and objects publishers (the recorder, and "
              "an algorithmic or simulated supervisor, which labels from them)", low=0,
              high=1000),
)  # fmt: skip


def _stamp(nanoseconds: int):
    msg = ClockMsg()
    msg.clock.sec, msg.clock.nanosec = divmod(nanoseconds, 1_000_000_000)
    return msg.clock


class Sim(Node):
    def __init__(self, **kwargs):
        super().__init__("sim", **kwargs)
        p = declare_parameters(self, PARAMS)
        self.env = HsrClutterEnv(
            image_width=p["image_width"],
            image_height=p["image_height"],
            horizon=p["horizon"],
            physics_substeps=p["physics_substeps"],
            control_rate_hz=p["control_rate_hz"],
        )
        self.declare_parameter(
            "object_names",
            list(self.env.object_names),
            ParameterDescriptor(
                description="order of the poses on hsr/objects (goal first)", read_only=True
            ),
        )
        self.add_post_set_parameters_callback(self.apply_callback)
        self.lockstep = p["lockstep"]
        self.period_ns = round(1e9 / p["control_rate_hz"])
        self.next_seed = p["seed"]
        self.episode = -1
        self.seed = None
        self.running = False
        self.offset_ns = 0  # sim time at the start of the current episode
        self.stamp_ns = 0  # sim time of the latest observation
        self.start_ns = 0  # sim time of the current episode's first observation
        self.stamp = None  # (sec, nanosec) of the observation awaiting its command
        self.ignored_commands = 0
        self.command = np.zeros(3)
        self.command_time = -math.inf  # wall time of the latest command (real-time mode)
        self.watchdog_tripped = False
        self.last_publish = 0.0
        self.waiting_since = time.monotonic()  # lockstep: the awaited command since
        self.held_since = None  # the first observation waits for subscribers since (wall time)
        self._camera_info = self._make_camera_info()

        self.clock_pub = self.create_publisher(ClockMsg, names.CLOCK, 10)
        # Lockstep: keep-last 100 writers, so a starved reader may lag 100 steps (qos.py).
        sensor, state = (qos.LOCKSTEP_QOS,) * 2 if self.lockstep else (qos.SENSOR_QOS, 10)
        self.image_pub = self.create_publisher(Image, names.IMAGE, sensor)
        self.info_pub = self.create_publisher(CameraInfo, names.CAMERA_INFO, sensor)
        self.joints_pub = self.create_publisher(JointState, names.JOINT_STATES, state)
        self.objects_pub = self.create_publisher(PoseArray, names.OBJECTS, state)
        self.episode_pub = self.create_publisher(DiagnosticStatus, names.EPISODE, qos.LATCHED_QOS)
        self.end_pub = self.create_publisher(DiagnosticStatus, names.EPISODE_END,
                                             qos.EVENT_LOG_QOS)  # fmt: skip
        command_sub = self.create_subscription(
            TwistStamped, names.EXECUTED_CMD, self.command_callback, qos.COMMAND_QOS
        )
        self.cmd_topic = command_sub.topic_name
        # lockstep_labels: the command of the awaited observation (held until its label
        # came) and whether that label came.
        self.wait_label = self.lockstep and p["lockstep_labels"]
        self.held_action, self.labelled = None, False
        self.label_topic = None
        if self.wait_label:
            label_sub = self.create_subscription(
                TwistStamped, names.SUPERVISOR_CMD, self.label_callback, qos.COMMAND_QOS
            )
            self.label_topic = label_sub.topic_name
        self.create_service(Trigger, names.RESET, self.reset_callback)
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        if self.lockstep:
            self.create_timer(RESEND_PERIOD / 4, self.resend_callback, clock=wall)
        else:
            self.create_timer(self.period_ns * 1e-9, self.control_callback, clock=wall)
        self.get_logger().info(
            f"lockstep={self.lockstep} image={p['image_width']}x{p['image_height']} "
            f"rate={p['control_rate_hz']} Hz horizon={p['horizon']} objects={self.env.object_names}"
        )
        if p["autostart"]:
            self.start_episode()

    # --- parameters -------------------------------------------------------------------
    def apply_callback(self, params) -> None:
        for param in params:
            if param.name == "seed":
                self.next_seed = param.value  # the next reset starts from it
            elif param.name == "horizon":
                self.env.horizon = param.value

    # --- episodes -----------------------------------------------------------------------
    def reset_callback(self, request, response):
        self.start_episode()
        response.success = True
        response.message = reset_message(self.episode, self.seed)
        return response

    def start_episode(self) -> None:
        if self.episode >= 0:
            # Sim time goes on from where the last episode stopped, one period later.
            self.offset_ns = self.stamp_ns + self.period_ns
        self.episode += 1
        self.seed, self.next_seed = self.next_seed, self.next_seed + 1
        self.observation = self.env.reset(self.seed)
        self.info = self.env.info
        self.running = True
        self.command = np.zeros(3)
        self.held_action, self.labelled = None, False
        self.watchdog_tripped = False
        self.get_logger().info(f"episode {self.episode} seed {self.seed}")
        self.held_since = time.monotonic()
        self._release_first()

    def _release_first(self) -> bool:
        """Publish the episode's first observation once the camera publisher has matched
        wait_for_subscribers subscriptions (or MATCH_TIMEOUT passed); True once it is out."""
        if self.held_since is None:
            return True
        image = self.get_parameter("wait_for_subscribers").value
        state = self.get_parameter("wait_for_state_subscribers").value
        counts = [("wait_for_subscribers", self.image_pub.get_subscription_count(), image),
                  ("wait_for_state_subscribers", self.joints_pub.get_subscription_count(), state),
                  ("wait_for_state_subscribers", self.objects_pub.get_subscription_count(),
                   state)]  # fmt: skip
        short = [(name, matched, wanted) for name, matched, wanted in counts if matched < wanted]
        late = time.monotonic() - self.held_since > MATCH_TIMEOUT
        if short and not late:
            return False
        for name, matched, wanted in short:
            self.get_logger().warning(f"episode {self.episode}: only {matched} of "
                                      f"{name}={wanted} subscriptions matched "
                                      f"after {MATCH_TIMEOUT:g} s; starting anyway")  # fmt: skip
        self.held_since = None
        self.publish_observation()
        return True

    # --- commands and stepping ------------------------------------------------------------
    def command_callback(self, msg: TwistStamped) -> None:
        action = twist_to_action(msg.twist)
        if not np.isfinite(action).all():
            self.get_logger().error(
                f"command on hsr/cmd_vel is not finite ({action.tolist()}): ignored",
                throttle_duration_sec=1.0,
            )
            return
        if not self.lockstep:
            stamp_ns = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            age = (self.stamp_ns - stamp_ns) * 1e-9
            timeout = self.get_parameter("watchdog_timeout").value
            if stamp_ns and age > timeout:  # a stalled sender's backlog (the module doc)
                self.ignored_commands += 1
                self.get_logger().warning(
                    f"command on {self.cmd_topic} stamped {age:.2f} s of sim time before the "
                    f"latest observation, more than watchdog_timeout ({timeout:g} s): ignored "
                    "as stale", throttle_duration_sec=1.0)  # fmt: skip
                return
            self.command, self.command_time = action, time.monotonic()
            return
        held = self.held_since is not None  # nothing of this episode is out yet
        if not self.running or held or stamp_key(msg.header) != self.stamp:
            self.ignored_commands += 1  # an answer to an older observation, or no episode
            return
        if self.wait_label and not self.labelled:
            self.held_action = action  # steps once the label of this observation comes
            return
        self.watchdog_tripped = False
        self.step(action)

    def label_callback(self, msg: TwistStamped) -> None:
        """lockstep_labels: the label of the awaited observation lets its command step."""
        held = self.held_since is not None
        if not self.running or held or stamp_key(msg.header) != self.stamp or self.labelled:
            return  # another observation's label, a resend's second one, or no episode
        self.labelled = True
        if self.held_action is not None:
            self.watchdog_tripped = False
            self.step(self.held_action)

    def control_callback(self) -> None:
        """Real time: one step per period with the latest command, zero once it is stale."""
        if not self.running or not self._release_first():
            return
        stale = time.monotonic() - self.command_time > self.get_parameter("watchdog_timeout").value
        if stale and not self.watchdog_tripped and self.command.any():
            self.get_logger().warning(f"no command within watchdog_timeout on {self.cmd_topic}:"
                                      " stopping the base")  # fmt: skip
        self.watchdog_tripped = stale
        self.step(np.zeros(3) if stale else self.command)

    def resend_callback(self) -> None:
        """Lockstep: republish an observation nobody answered (a late subscriber, a lost one);
        trip the watchdog once its command is watchdog_timeout late (the base stays still)."""
        if not self.running or not self._release_first():
            return
        now = time.monotonic()
        timeout = self.get_parameter("watchdog_timeout").value
        if not self.watchdog_tripped and now - self.waiting_since > timeout:
            self.watchdog_tripped = True  # the next resend's hsr/episode carries it
            self.get_logger().warning(
                f"lockstep: no {self._awaited()} for step {self.info['step']} within "
                f"watchdog_timeout ({timeout:g} s): the base stays stopped until one comes"
            )
        if now - self.last_publish > RESEND_PERIOD:
            self.publish_observation(resend=True)

    def _awaited(self) -> str:
        """What lockstep still waits for, in words: the command, the label, or both."""
        missing = []
        if self.held_action is None:
            missing.append(f"command on {self.cmd_topic}")
        if self.wait_label and not self.labelled:
            missing.append(f"label on {self.label_topic}")
        return " and no ".join(missing)

    def _step_needs(self) -> str:
        """What a lockstep step needs, in words."""
        return "a command and its label" if self.wait_label else "a command"

    def step(self, action: np.ndarray) -> None:
        self.held_action, self.labelled = None, False
        self.observation, self.info = self.env.step(action)
        if self.info["done"]:
            self.running = False
            outcome = "success" if self.info["success"] else "horizon reached"
            self.get_logger().info(
                f"episode {self.episode} seed {self.seed}: {outcome} at step {self.info['step']}"
            )
        self.publish_observation()
        if not self.running:  # its final status once more, where no reader misses it
            self.end_pub.publish(self._status().to_msg())

    # --- publishing -----------------------------------------------------------------------
    def publish_observation(self, resend: bool = False) -> None:
        """Publish the current observation, all stamped with its sim time.

        The image goes first, then the state the expert uses: whoever answers can start
        while the rest is published (lockstep waits for that answer). `resend`: the same
        observation again (lockstep), so its command's wait goes on.
        """
        if not resend:
            self.waiting_since = time.monotonic()
        obs = self.observation
        self.stamp_ns = self.offset_ns + round(obs.time * 1e9)
        if obs.step == 0:
            self.start_ns = self.stamp_ns
        stamp = _stamp(self.stamp_ns)
        self.stamp = (stamp.sec, stamp.nanosec)

        image = Image()
        image.header.stamp = stamp
        image.header.frame_id = "head_camera"
        image.height, image.width = obs.image.shape[:2]
        image.encoding = "rgb8"
        image.step = 3 * image.width
        image.data = obs.image.tobytes()  # ~60x faster than assigning the array
        self.image_pub.publish(image)

        joints = JointState()
        joints.header.stamp = stamp
        joints.header.frame_id = "base_footprint"
        joints.name = list(obs.joint_names)
        joints.position = obs.joint_positions.tolist()
        self.joints_pub.publish(joints)

        objects = PoseArray()
        objects.header.stamp = stamp
        objects.header.frame_id = "world"
        for x, y, z, qw, qx, qy, qz in obs.object_poses.tolist():
            pose = Pose()
            pose.position.x, pose.position.y, pose.position.z = x, y, z
            o = pose.orientation
            o.w, o.x, o.y, o.z = qw, qx, qy, qz
            objects.poses.append(pose)
        self.objects_pub.publish(objects)

        self._camera_info.header.stamp = stamp
        self.info_pub.publish(self._camera_info)
        clock = ClockMsg()
        clock.clock = stamp
        self.clock_pub.publish(clock)
        self.episode_pub.publish(self._episode_status())
        self.last_publish = time.monotonic()

    def _episode_status(self):
        """hsr/episode; with the watchdog tripped, level WARN and a message saying what the
        base does (its values stay the contract's: no key is added)."""
        msg = self._status().to_msg()
        # Real time: a sim nobody has commanded yet is idle, not stalled.
        heard = self.lockstep or self.command_time > -math.inf
        if self.watchdog_tripped and self.running and heard:
            timeout = self.get_parameter("watchdog_timeout").value
            msg.level = DiagnosticStatus.WARN
            msg.message = (
                f"no {self._awaited()} for {timeout:g} s: "
                + (f"the base stays stopped (lockstep steps only on {self._step_needs()})"
                   if self.lockstep else "the base is stopped (zero command)")
            )  # fmt: skip
        return msg

    def _status(self) -> EpisodeStatus:
        info = self.info
        return EpisodeStatus(
            episode=self.episode,
            stamp=self.stamp_ns,  # sim time of the observation, ns: routes stamped data
            start_stamp=self.start_ns,  # stamp of the episode's first observation
            seed=self.seed,
            step=info["step"],
            done=not self.running,
            success=bool(info["success"]),
            goal_visible=bool(info["goal_visible"]),
            path_clear=bool(info["path_clear"]),
            goal_pixels=int(info["goal_pixels"]),
        )

    def _make_camera_info(self) -> CameraInfo:
        height, width = self.env.image_size
        fy = 0.5 * height / math.tan(math.radians(world.CAMERA_FOVY) / 2)
        fx, cx, cy = fy, (width - 1) / 2, (height - 1) / 2  # square pixels
        info = CameraInfo()
        info.header.frame_id = "head_camera"
        info.width, info.height = width, height
        info.distortion_model = "plumb_bob"
        info.d = [0.0] * 5
        info.k = [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]
        info.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        info.p = [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0]
        return info

    def destroy_node(self):
        self.env.close()
        return super().destroy_node()


def main(args=None):
    return run_node(Sim, "sim", args, params=PARAMS, doc=__doc__)


if __name__ == "__main__":
    sys.exit(main())
