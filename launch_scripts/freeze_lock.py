"""Print exact pins of the distributions pip installed into this environment.

`pip freeze` also lists metadata that the ROS wheels carry inside them (`rclpy==7.1.5`,
`std_msgs==5.3.6`, ...): those names exist on no index, so only distributions with pip's
INSTALLER record are pinned. The project's own packages (built by colcon) are left out.
"""

from importlib import metadata

pins = set()
for dist in metadata.distributions():
    if (dist.read_text("INSTALLER") or "").strip() != "pip":
        continue
    name = dist.metadata["Name"]
    if name == "pip":
        continue
    version = dist.version.split("+")[0]  # torch==2.13.0 matches the local 2.13.0+cpu build
    pins.add(f"{name}=={version}")
print("# Exact pins of everything in .venv; regenerate with: make relock")
print("\n".join(sorted(pins, key=str.lower)))
