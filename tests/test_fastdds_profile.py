"""The graph's Fast DDS profile (dart_interface/fastdds.xml) is what a node gets from env.sh."""

import os
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PROFILE = ROOT / "src" / "dart_interface" / "dart_interface" / "fastdds.xml"
NODE = "import rclpy, time; rclpy.init(); node = rclpy.create_node('shm_probe'); time.sleep(30)"


def test_env_sh_exports_the_profile_unless_one_is_set():
    script = "source launch_scripts/env.sh && echo $FASTRTPS_DEFAULT_PROFILES_FILE"
    env = {k: v for k, v in os.environ.items() if k != "FASTRTPS_DEFAULT_PROFILES_FILE"}
    out = subprocess.run(["bash", "-c", script], cwd=ROOT, env=env, capture_output=True,
                         text=True, check=True)  # fmt: skip
    assert out.stdout.strip() == str(PROFILE)
    out = subprocess.run(["bash", "-c", script], cwd=ROOT, capture_output=True, text=True,
                         env={**env, "FASTRTPS_DEFAULT_PROFILES_FILE": "/mine.xml"})  # fmt: skip
    assert out.stdout.strip() == "/mine.xml"


@pytest.mark.skipif(not Path("/dev/shm").is_dir(), reason="no /dev/shm")
def test_a_node_gets_a_shared_memory_segment_that_holds_camera_images(domain):
    """Fast DDS makes one segment file per participant in /dev/shm, of the profile's
    segment_size (default 512 KiB: not one 0.9 MB VGA image)."""
    ns = "{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}"
    size = int(ET.parse(PROFILE).find(f".//{ns}segment_size").text)
    assert size >= 30 * 921_600  # ten VGA images in flight on each of three cameras
    before = set(Path("/dev/shm").glob("fastrtps_*"))
    env = {
        **os.environ,
        "ROS_DOMAIN_ID": str(domain),
        "FASTRTPS_DEFAULT_PROFILES_FILE": str(PROFILE),
    }
    node = subprocess.Popen([sys.executable, "-c", NODE], env=env, stderr=subprocess.PIPE,
                            text=True)  # fmt: skip
    try:
        deadline, new = time.monotonic() + 20, []
        while time.monotonic() < deadline and not new:
            time.sleep(0.2)
            new = [p for p in set(Path("/dev/shm").glob("fastrtps_*")) - before
                   if p.stat().st_size > 1 << 20]  # fmt: skip
    finally:
        node.kill()
        stderr = node.communicate()[1]
    assert new, f"no new segment over 1 MiB in /dev/shm; stderr: {stderr}"
    assert max(p.stat().st_size for p in new) >= size
    assert "XMLPARSER" not in stderr and "Error" not in stderr, stderr
