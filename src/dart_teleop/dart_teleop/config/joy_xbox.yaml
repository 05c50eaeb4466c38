# Xbox controller (Linux xpad driver; joy_linux and `ros2 run dart_teleop joy` number it alike)
# for the teleop's joy source, in teleop_twist_joy's parameter names:
#
#   ros2 run dart_teleop teleop --ros-args -p source:=joy \
#       --params-file ros2_ws/install/dart_teleop/share/dart_teleop/config/joy_xbox.yaml
#   (from Python: dart_teleop.joy.layout_path("xbox"))
#
# axes:    0 LX, 1 LY, 2 LT, 3 RX, 4 RY, 5 RT, 6 d-pad X, 7 d-pad Y  (left/up +1, ROS joy's signs)
# buttons: 0 A, 1 B, 2 X, 3 Y, 4 LB, 5 RB, 6 back, 7 start, 8 guide, 9 LS, 10 RS
# Doubles need a decimal point (0.1, not 0); -1 is "none" for a button or an axis.
teleop:
  ros__parameters:
    require_enable_button: true
    enable_button: 4          # LB: hold to move (deadman); release: stop
    enable_turbo_button: 5    # RB: hold for turbo speeds (enables on its own, as in teleop_twist_joy)
    axis_linear:
      x: 1                    # left stick up/down: forward/back
      y: 0                    # left stick left/right: strafe left/right
    axis_angular:
      yaw: 3                  # right stick left/right: turn left/right
    scale_linear:
      x: 0.1                  # m/s at full stick
      y: 0.1
    scale_angular:
      yaw: 0.1                # rad/s at full stick
    scale_linear_turbo:
      x: 0.2                  # the actuator limit
      y: 0.2
    scale_angular_turbo:
      yaw: 0.2
    joy_timeout: 0.5          # s without a Joy before the robot stops (the driver repeats at 20 Hz)
    button_next: 0            # A: next episode
    button_discard: 1         # B: discard this episode and re-record its start
    button_pause: 7           # start: pause / resume
    button_quit: 6            # back: stop the robot and end the session
