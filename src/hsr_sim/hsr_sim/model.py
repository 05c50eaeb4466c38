"""The MJCF world, generated from code: an HSR-like robot in front of a cupboard shelf.

World frame: x points from the robot's start pose into the cupboard, z up, the floor at z = 0.
The robot base is planar (slide x, slide y, hinge theta) and driven by velocity actuators with
force limits, so it pushes objects through contact. Torso, arm and head are rigid in the
paper's pose (`HELD_JOINTS`): the link transforms below are those joints' values, so the hand
reaches forward into the shelf at object height and the head camera looks down at the shelf.
Lengths follow the HSR's published kinematics (arm_lift at 0.340 m, arm_flex 0.141 m ahead
and 0.078 m left of the base centre, 0.345 m arm, torso rising by half the arm lift).

Collision bits: floor (1, 1); shelf and objects (1, 3); robot (2, 0). So the robot touches
the shelf and the objects but neither the floor nor itself, and objects touch everything.
"""

from dataclasses import dataclass

import mujoco
import numpy as np

# ---- the robot ----
BASE_RADIUS = 0.2  # m
BASE_HEIGHT = 0.3  # m
HELD_JOINTS = {  # the paper's pose, held rigid (rad, or m for the lifts)
    "arm_lift_joint": 0.23,
    "arm_flex_joint": -1.57,
    "arm_roll_joint": 0.0,
    "wrist_flex_joint": 0.0,
    "wrist_roll_joint": 0.0,
    "torso_lift_joint": 0.115,  # coupled to arm_lift / 2 on the HSR
    "head_pan_joint": 0.0,
    "head_tilt_joint": -0.4,
}
BASE_JOINTS = ("base_x", "base_y", "base_theta")
ARM_LIFT_Z = 0.340  # arm_lift_joint origin above the floor at zero lift
ARM_FLEX_OFFSET = (0.141, 0.078)  # arm_flex_joint origin from the base centre (x, y)
ARM_LENGTH = 0.345  # arm_flex to wrist
HAND_LENGTH = 0.21  # wrist to fingertips
HAND_HALF_WIDTH = 0.05  # lateral half width of the palm, the widest part of the hand
HAND_HALF_HEIGHT = 0.03
TORSO_TOP = 0.752  # torso_lift_joint origin at zero lift
CAMERA_FOVY = 45.0  # degrees, about the HSR head RGB-D camera's vertical field of view
# Fingertip centre in the base frame, x forward, y left (the arm is offset to the left).
GRIPPER_OFFSET = np.array(
    [ARM_FLEX_OFFSET[0] + ARM_LENGTH + HAND_LENGTH, ARM_FLEX_OFFSET[1]], dtype=np.float64
)
BASE_KV = (1000.0, 1000.0, 60.0)  # velocity gains: N/(m/s), N/(m/s), N m/(rad/s)
BASE_FORCE_LIMIT = (150.0, 150.0, 40.0)  # N, N, N m

# ---- the cupboard ----
SHELF_X0 = 0.75  # front edge of the shelf board
SHELF_DEPTH = 0.40  # front edge to back wall
SHELF_WIDTH = 1.20  # between the side walls, centred on y = 0
SHELF_Z = 0.50  # top of the shelf board
SHELF_CLEARANCE = 0.42  # shelf board to the cupboard's top board
WALL = 0.02  # wall thickness
# A divider board splits the back of the shelf into two bays (y > 0 and y < 0): it runs from
# DIVIDER_FRONT behind the shelf's front edge to the back wall, shelf board to top board.
DIVIDER_FRONT = 0.10


@dataclass(frozen=True)
class ObjectSpec:
    """A household object with YCB dimensions; boxes and bottles are boxes, cans cylinders."""

    name: str
    shape: str  # "box" or "cylinder"
    size: tuple[float, float, float]  # full extents x, y, z of the body (cylinder: d, d, h), m
    mass: float  # kg
    rgba: tuple[float, float, float, float]
    cap: float = 0.0  # height of a bottle cap on top, m (0: none)

    @property
    def half_extents(self) -> np.ndarray:
        return np.array(self.size, dtype=np.float64) / 2.0


GOAL = ObjectSpec(
    "mustard_bottle", "box", (0.058, 0.095, 0.165), 0.603, (0.95, 0.78, 0.05, 1), 0.025
)
OBSTACLES = (
    ObjectSpec("cracker_box", "box", (0.060, 0.158, 0.210), 0.411, (0.80, 0.12, 0.10, 1)),
    ObjectSpec("bleach_cleanser", "box", (0.065, 0.098, 0.220), 1.131, (0.92, 0.92, 0.96, 1), 0.03),
    ObjectSpec("sugar_box", "box", (0.038, 0.089, 0.175), 0.514, (0.93, 0.88, 0.62, 1)),
    ObjectSpec("master_chef_can", "cylinder", (0.102, 0.102, 0.139), 0.414, (0.15, 0.35, 0.70, 1)),
    ObjectSpec("tomato_soup_can", "cylinder", (0.066, 0.066, 0.101), 0.349, (0.85, 0.30, 0.20, 1)),
)
OBJECTS = (GOAL, *OBSTACLES)  # goal first, the order of every object array
OBJECT_NAMES = tuple(spec.name for spec in OBJECTS)

_ROBOT = 'contype="2" conaffinity="0"'
_STATIC = 'contype="1" conaffinity="3"'
_VISUAL = 'contype="0" conaffinity="0"'


def _vec(values) -> str:
    return " ".join(f"{v:.6g}" for v in values)


def _axis_angle(axis, angle: float) -> str:
    quat = np.zeros(4)
    mujoco.mju_axisAngle2Quat(quat, np.asarray(axis, dtype=np.float64), angle)
    return _vec(quat)


def _box(name: str, lo, hi, rgba, flags: str = _STATIC) -> str:
    """An axis-aligned box geom from its lower and upper corners."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    return (
        f'<geom name="{name}" type="box" pos="{_vec((lo + hi) / 2)}" size="{_vec((hi - lo) / 2)}"'
        f' rgba="{_vec(rgba)}" {flags}/>'
    )


def _robot_xml() -> str:
    lift = HELD_JOINTS["arm_lift_joint"]
    # arm_flex and head_tilt turn about -y: negative values point the arm forward, tilt down.
    arm_quat = _axis_angle((0, -1, 0), HELD_JOINTS["arm_flex_joint"])
    tilt_quat = _axis_angle((0, -1, 0), HELD_JOINTS["head_tilt_joint"])
    head_z = TORSO_TOP + HELD_JOINTS["torso_lift_joint"]
    grey, white, black = (0.3, 0.3, 0.32, 1), (0.9, 0.9, 0.9, 1), (0.1, 0.1, 0.1, 1)
    return f"""
    <body name="base" pos="0 0 0">
      <joint name="base_x" type="slide" axis="1 0 0"/>
      <joint name="base_y" type="slide" axis="0 1 0"/>
      <joint name="base_theta" type="hinge" axis="0 0 1"/>
      <geom name="base" type="cylinder" size="{BASE_RADIUS} {BASE_HEIGHT / 2}"
            pos="0 0 {BASE_HEIGHT / 2}" mass="30" rgba="{_vec(white)}" {_ROBOT}/>
      <geom name="torso" type="box" size="0.08 0.1 {(head_z - BASE_HEIGHT) / 2}"
            pos="-0.03 0 {(head_z + BASE_HEIGHT) / 2}" mass="6" rgba="{_vec(white)}" {_ROBOT}/>
      <body name="arm_lift_link" pos="0 0 {ARM_LIFT_Z + lift}">
        <geom name="arm_carriage" type="box" size="0.04 0.06 0.05" pos="0.08 0.04 0"
              mass="1" rgba="{_vec(grey)}" {_ROBOT}/>
        <body name="arm_flex_link" pos="{_vec(ARM_FLEX_OFFSET)} 0" quat="{arm_quat}">
          <geom name="arm" type="box" size="0.035 0.035 {ARM_LENGTH / 2}"
                pos="0 0 {ARM_LENGTH / 2}" mass="1.5" rgba="{_vec(white)}" {_ROBOT}/>
          <body name="hand" pos="0.005 0 {ARM_LENGTH}">
            <geom name="wrist" type="cylinder" size="0.035 0.03" pos="0 0 0.03"
                  mass="0.3" rgba="{_vec(grey)}" {_ROBOT}/>
            <geom name="palm" type="box" size="{HAND_HALF_HEIGHT} {HAND_HALF_WIDTH} 0.04"
                  pos="0 0 0.1" mass="0.4" rgba="{_vec(grey)}" {_ROBOT}/>
            <geom name="fingers" type="box" size="0.012 0.025 0.035"
                  pos="0 0 {HAND_LENGTH - 0.035}" mass="0.1" rgba="{_vec(black)}" {_ROBOT}/>
            <site name="gripper" pos="0 0 {HAND_LENGTH}" size="0.01"/>
          </body>
        </body>
      </body>
      <body name="head_tilt_link" pos="0.02 0 {head_z + 0.12}" quat="{tilt_quat}">
        <geom name="head" type="box" size="0.06 0.11 0.06" pos="-0.01 0 0.03"
              mass="2" rgba="{_vec(white)}" {_VISUAL}/>
        <geom name="head_camera_housing" type="box" size="0.015 0.09 0.02" pos="0.065 0 0.09"
              rgba="{_vec(black)}" {_VISUAL}/>
        <camera name="head_camera" pos="0.085 0 0.09" xyaxes="0 -1 0 0 0 1" fovy="{CAMERA_FOVY}"/>
      </body>
    </body>"""


def _actuator_xml() -> str:
    return "\n".join(
        f'<velocity name="{joint}" joint="{joint}" kv="{kv}" forcelimited="true"'
        f' forcerange="{-force} {force}" ctrllimited="true" ctrlrange="-0.5 0.5"/>'
        for joint, kv, force in zip(BASE_JOINTS, BASE_KV, BASE_FORCE_LIMIT, strict=True)
    )


def _cupboard_xml() -> str:
    x0, x1 = SHELF_X0, SHELF_X0 + SHELF_DEPTH
    half_w, top = SHELF_WIDTH / 2, SHELF_Z + SHELF_CLEARANCE
    wood, board = (0.55, 0.40, 0.26, 1), (0.78, 0.70, 0.56, 1)
    return "\n".join(
        (
            _box("cabinet", (x0, -half_w - WALL, 0), (x1 + WALL, half_w + WALL, SHELF_Z), board),
            _box("wall_left", (x0, half_w, SHELF_Z), (x1 + WALL, half_w + WALL, top), wood),
            _box("wall_right", (x0, -half_w - WALL, SHELF_Z), (x1 + WALL, -half_w, top), wood),
            _box("wall_back", (x1, -half_w, SHELF_Z), (x1 + WALL, half_w, top), wood),
            _box("divider", (x0 + DIVIDER_FRONT, -WALL / 2, SHELF_Z), (x1, WALL / 2, top), wood),
            _box(
                "top_board", (x0, -half_w - WALL, top), (x1 + WALL, half_w + WALL, top + WALL), wood
            ),
        )
    )


def _object_xml(spec: ObjectSpec, index: int) -> str:
    half = spec.half_extents
    size = _vec(half) if spec.shape == "box" else _vec((half[0], half[2]))  # cylinder: r, h/2
    # A parking spot on the shelf; the task places every object before an episode starts.
    pos = (SHELF_X0 + 0.1, -SHELF_WIDTH / 2 + 0.08 + 0.15 * index, SHELF_Z + half[2])
    cap = ""
    if spec.cap:
        cap = (
            f'<geom name="{spec.name}_cap" type="cylinder" size="0.015 {spec.cap / 2}"'
            f' pos="0 0 {half[2] + spec.cap / 2}" mass="0.01" rgba="0.2 0.3 0.8 1" {_STATIC}/>'
        )
    return f"""
    <body name="{spec.name}" pos="{_vec(pos)}">
      <freejoint name="{spec.name}"/>
      <geom name="{spec.name}" type="{spec.shape}" size="{size}" mass="{spec.mass}"
            rgba="{_vec(spec.rgba)}" {_STATIC}/>
      {cap}
    </body>"""


def build_mjcf(*, image_width: int, image_height: int, timestep: float) -> str:
    """The world as an MJCF string.

    Rendering is set up for speed with software OpenGL: the offscreen buffer is sized to the
    camera image, and there are no shadows, reflections or multisampling (measured on llvmpipe:
    about 25x faster than the defaults, multisampling alone doubling an RGB frame's cost).
    """
    objects = "".join(_object_xml(spec, i) for i, spec in enumerate(OBJECTS))
    return f"""
<mujoco model="hsr_clutter">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{timestep}" integrator="implicitfast"/>
  <statistic extent="1.5" center="0.6 0 0.6"/>
  <visual>
    <global offwidth="{image_width}" offheight="{image_height}"/>
    <quality shadowsize="0" offsamples="0"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.45 0.45 0.45" specular="0 0 0"/>
  </visual>
  <default>
    <geom friction="0.6 0.005 0.0001"/>
  </default>
  <worldbody>
    <light name="ceiling" pos="0.3 0 2.5" dir="0.3 0 -1" directional="true" castshadow="false"
           diffuse="0.5 0.5 0.5"/>
    <geom name="floor" type="plane" size="3 3 0.1" rgba="0.62 0.62 0.60 1"
          contype="1" conaffinity="1"/>
    {_cupboard_xml()}
    {_robot_xml()}
    {objects}
  </worldbody>
  <actuator>
    {_actuator_xml()}
  </actuator>
</mujoco>"""


def build_model(*, image_width: int, image_height: int, timestep: float) -> mujoco.MjModel:
    """The compiled world."""
    xml = build_mjcf(image_width=image_width, image_height=image_height, timestep=timestep)
    return mujoco.MjModel.from_xml_string(xml)
