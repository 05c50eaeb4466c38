"""Secured DDS (issue 12): the keystore maker, the env plumbing, and what the wheels can do.

The finding this module pins (docs/security.md): the Fast DDS of the PyPI wheels has no
DDS-Security plugins, so a process given a valid enclave cannot even create its node, under
Enforce and under Permissive alike, and the only configuration that runs is an unsecured one,
which any process on the domain reads and writes. Those tests fail the day the wheels change;
then `test_only_credentialed_processes_talk`, skipped here, runs instead: a secured camera
and a secured listener talk, and an uncredentialed process neither reads the camera nor
reaches the camera's `hsr/cmd_vel` subscription.

Real processes over real DDS, each child a small rclpy script written to tmp_path; the
keystore is made in tmp_path by launch_scripts/make_keystore.py (plain openssl).
"""

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import rclpy
from geometry_msgs.msg import TwistStamped
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import Image

from dart_bringup import security
from dart_bringup.launch import Process, spin_until
from dart_interface.names import EXECUTED_CMD, IMAGE
from dart_interface.qos import COMMAND_QOS, SENSOR_QOS

pytestmark = pytest.mark.graph
MAKE_KEYSTORE = Path(__file__).parents[1] / "launch_scripts" / "make_keystore.py"
INTRUDER_X = 9.0  # twist.linear.x of the uncredentialed process's commands

CHILD = textwrap.dedent(f"""
    import sys
    import rclpy
    from geometry_msgs.msg import TwistStamped
    from sensor_msgs.msg import Image
    from dart_interface.names import EXECUTED_CMD, IMAGE
    from dart_interface.qos import COMMAND_QOS, SENSOR_QOS

    role = sys.argv[1]
    rclpy.init()
    try:
        node = rclpy.create_node(role)
    except Exception as error:
        print("node failed:", error, flush=True)
        sys.exit(3)
    print("node up", flush=True)
    if role == "camera":  # the sim's side: publishes the image, executes commands
        image = Image(height=2, width=2, encoding="rgb8", step=6, data=bytes(12))
        pub = node.create_publisher(Image, IMAGE, SENSOR_QOS)
        node.create_timer(0.05, lambda: pub.publish(image))
        seen = {{"own": 0, "intruder": 0}}
        def on_cmd(msg):
            seen["intruder" if msg.twist.linear.x == {INTRUDER_X} else "own"] += 1
            print(f"cmd_vel own {{seen['own']}} intruder {{seen['intruder']}}", flush=True)
        node.create_subscription(TwistStamped, EXECUTED_CMD, on_cmd, COMMAND_QOS)
    else:  # the injector's side: reads the image, publishes commands
        count = [0]
        def on_image(msg):
            count[0] += 1
            print(f"images count {{count[0]}}", flush=True)
        node.create_subscription(Image, IMAGE, on_image, SENSOR_QOS)
        cmd = TwistStamped()
        cmd.twist.linear.x = 1.0
        pub = node.create_publisher(TwistStamped, EXECUTED_CMD, COMMAND_QOS)
        node.create_timer(0.05, lambda: pub.publish(cmd))
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
""")


@pytest.fixture(autouse=True)
def unsecured_test_process(monkeypatch):
    """This process (the ros_context's node) is the one without credentials."""
    for name in security.SECURITY_VARS:
        monkeypatch.delenv(name, raising=False)


def make_keystore(keystore: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(MAKE_KEYSTORE), str(keystore), *args],
        capture_output=True,
        text=True,
        timeout=60,
    )


@pytest.fixture
def keystore(tmp_path):
    done = make_keystore(tmp_path / "ks", "--enclave", "/camera", "--enclave", "/injector")
    assert done.returncode == 0, done.stderr
    return tmp_path / "ks"


def child(tmp_path, monkeypatch, role, domain, env=None) -> Process:
    """A child rclpy process in `role` with the ROS_SECURITY_* variables `env` (none: unsecured)."""
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    with monkeypatch.context() as m:
        for name, value in (env or {}).items():
            m.setenv(name, value)
        return Process(
            [sys.executable, str(script), role],
            name=f"{role}-{len(env or {})}vars",
            domain=domain,
            log_dir=tmp_path,
        )


def last_count(log: str, prefix: str, key: str = "count") -> int:
    """From the child's last `PREFIX key N key N` line, the N of `key` (0 before any)."""
    lines = [line.split()[1:] for line in log.splitlines() if line.startswith(prefix + " ")]
    return int(dict(zip(lines[-1][::2], lines[-1][1::2], strict=True))[key]) if lines else 0


def openssl(*args) -> subprocess.CompletedProcess:
    return subprocess.run(["openssl", *map(str, args)], capture_output=True, text=True)


# -- the keystore maker -------------------------------------------------------------------


def test_keystore_has_the_sros2_layout_and_verifies(keystore):
    enclave = keystore / "enclaves" / "camera"
    for name in (*security.ENCLAVE_FILES, "permissions.xml"):
        assert (enclave / name).is_file(), name
    for name in ("identity_ca.cert.pem", "permissions_ca.cert.pem", "governance.p7s"):
        assert (enclave / name).is_symlink() and not Path((enclave / name).readlink()).is_absolute()
    assert (keystore / "private/ca.key.pem").stat().st_mode & 0o077 == 0
    assert (enclave / "key.pem").stat().st_mode & 0o077 == 0
    # The identity chains to the identity CA and names the enclave.
    assert (
        openssl(
            "verify", "-CAfile", enclave / "identity_ca.cert.pem", enclave / "cert.pem"
        ).returncode
        == 0
    )
    subject = openssl("x509", "-in", enclave / "cert.pem", "-noout", "-subject").stdout
    assert subject.strip() == "subject=CN = /camera"
    # Governance and permissions are S/MIME signed by the permissions CA, and the signed
    # content is the XML beside it; a changed byte breaks the signature.
    for signed, xml in (
        (enclave / "governance.p7s", keystore / "enclaves/governance.xml"),
        (enclave / "permissions.p7s", enclave / "permissions.xml"),
    ):
        out = openssl(
            "smime",
            "-verify",
            "-text",
            "-in",
            signed,
            "-CAfile",
            enclave / "permissions_ca.cert.pem",
            "-purpose",
            "any",
        )
        assert out.returncode == 0, out.stderr
        assert out.stdout.replace("\r\n", "\n") == xml.read_text()
    forged = keystore / "forged.p7s"
    forged.write_text((enclave / "permissions.p7s").read_text().replace("DENY", "ALLO", 1))
    assert (
        openssl(
            "smime",
            "-verify",
            "-text",
            "-in",
            forged,
            "-CAfile",
            enclave / "permissions_ca.cert.pem",
            "-purpose",
            "any",
        ).returncode
        != 0
    )


def test_permissions_and_governance_say_what_the_docs_say(keystore):
    governance = (keystore / "enclaves/governance.xml").read_text()
    assert "<allow_unauthenticated_participants>false<" in governance
    assert "<min>0</min><max>232</max>" in governance  # the test domains 1-100 included
    assert governance.count("<enable_read_access_control>true<") == 1
    camera = (keystore / "enclaves/camera/permissions.xml").read_text()
    injector = (keystore / "enclaves/injector/permissions.xml").read_text()
    assert "<subject_name>CN=/camera</subject_name>" in camera
    # Only the injector (and the policy) may publish the executed command.
    assert "<deny_rule>" in camera and "<topic>rt/hsr/cmd_vel</topic>" in camera
    assert camera.index("<deny_rule>") < camera.index("<allow_rule>")
    assert "<deny_rule>" not in injector and "<default>DENY</default>" in injector


def test_rerun_keeps_the_ca_and_adds_enclaves(keystore):
    ca = (keystore / "public/ca.cert.pem").read_bytes()
    cert = (keystore / "enclaves/camera/cert.pem").read_bytes()
    done = make_keystore(keystore, "--enclave", "/camera", "--enclave", "/robot2/injector")
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[:2] == ["kept enclave /camera", "made enclave /robot2/injector"]
    assert (keystore / "public/ca.cert.pem").read_bytes() == ca
    assert (keystore / "enclaves/camera/cert.pem").read_bytes() == cert
    assert (
        openssl(
            "verify",
            "-CAfile",
            keystore / "public/ca.cert.pem",
            keystore / "enclaves/robot2/injector/cert.pem",
        ).returncode
        == 0
    )


@pytest.mark.parametrize(
    "args, message",
    [
        (["--enclave", "camera"], "--enclave: expected an absolute path of ROS name tokens"),
        (["--enclave", "/a b"], "--enclave: expected an absolute path"),
        (["--domains", "5-300"], "--domains: expected 0 <= MIN <= MAX <= 232; got '5-300'"),
        (["--domains", "x"], "--domains: expected ID or MIN-MAX"),
        (["--days", "0"], "--days: expected a number of days >= 1; got 0"),
    ],
)
def test_keystore_maker_refuses_bad_input(tmp_path, args, message):
    done = make_keystore(tmp_path / "ks", *args)
    assert done.returncode == 2
    assert message in done.stderr


# -- the env plumbing -----------------------------------------------------------------------


def test_security_env_names_the_enclave_of_each_child(keystore):
    assert security.enclave_for("sim") == "/sim"
    assert security.enclave_for("injector", "/robot2/") == "/robot2/injector"
    env = security.security_env(keystore, security.enclave_for("camera"))
    assert env == {
        "ROS_SECURITY_ENABLE": "true",
        "ROS_SECURITY_STRATEGY": "Enforce",
        "ROS_SECURITY_KEYSTORE": str(keystore.resolve()),
        "ROS_SECURITY_ENCLAVE_OVERRIDE": "/camera",
    }
    assert security.security_env(keystore, "/injector", "Permissive")["ROS_SECURITY_STRATEGY"] == (
        "Permissive"
    )


@pytest.mark.parametrize(
    "keystore_name, enclave, strategy, message",
    [
        (
            "ks",
            "/camera",
            "enforce",
            "ROS_SECURITY_STRATEGY: expected one of ['Enforce', 'Permissive']",
        ),
        (
            "missing",
            "/camera",
            "Enforce",
            "ROS_SECURITY_KEYSTORE: expected a keystore with an enclaves/",
        ),
        ("ks", "camera", "Enforce", "ROS_SECURITY_ENCLAVE_OVERRIDE: expected an absolute enclave"),
        ("ks", "/sim", "Enforce", "enclaves there: ['/camera', '/injector']"),
    ],
)
def test_security_env_refuses_what_cannot_work(keystore, keystore_name, enclave, strategy, message):
    with pytest.raises(security.SecurityError) as error:
        security.security_env(keystore.parent / keystore_name, enclave, strategy)
    assert message in str(error.value)
    with pytest.raises(security.SecurityError, match="namespace: expected an absolute"):
        security.enclave_for("sim", "robot2")


def test_plugin_probe_tells_a_security_build_from_these_wheels(tmp_path):
    built = tmp_path / "libfastdds.so"
    built.write_bytes(b"\0".join(security.PLUGIN_MARKERS))
    assert security.fastdds_has_security(built)
    built.write_bytes(security.PLUGIN_MARKERS[0])
    assert not security.fastdds_has_security(built)
    # The installed library: the finding. This fails the day the wheels ship the plugins.
    installed = security.fastdds_library()
    assert installed is not None and installed.name.startswith(security.FASTDDS_LIBS)
    assert not security.fastdds_has_security(), f"{installed} has DDS-Security now: see module doc"
    with pytest.raises(security.SecurityUnavailable, match="has no DDS-Security plugins") as error:
        security.require_security()
    assert "-DSECURITY=ON" in str(error.value)
    # So a secured session refuses before it checks (or starts) anything.
    with pytest.raises(security.SecurityUnavailable, match=r"docs/security\.md"):
        security.secure_graph_env(tmp_path, ["sim", "injector"])


# -- over DDS -------------------------------------------------------------------------------


@pytest.mark.skipif(not security.fastdds_has_security(), reason="Fast DDS without DDS-Security")
def test_only_credentialed_processes_talk(tmp_path, monkeypatch, keystore, domain, ros_context):
    camera = child(
        tmp_path, monkeypatch, "camera", domain, security.security_env(keystore, "/camera")
    )
    injector = child(
        tmp_path, monkeypatch, "injector", domain, security.security_env(keystore, "/injector")
    )
    with camera, injector:
        images, node = intruder(ros_context)
        executor = SingleThreadedExecutor(context=ros_context)
        executor.add_node(node)
        # The secured pair talks both ways, for long enough that an intruder would match.
        assert spin_until(
            executor,
            lambda: (
                last_count(injector.log(), "images") >= 60
                and last_count(camera.log(), "cmd_vel", "own") >= 60
            ),
            timeout=60,
        ), camera.log() + injector.log()
        assert images == []  # the uncredentialed process reads no image
        assert last_count(camera.log(), "cmd_vel", "intruder") == 0  # and reaches no cmd_vel reader


def intruder(context):
    """A node without credentials: it subscribes to the image and publishes `hsr/cmd_vel`."""
    node = rclpy.create_node("intruder", context=context)
    images = []
    node.create_subscription(Image, IMAGE, images.append, SENSOR_QOS)
    cmd = TwistStamped()
    cmd.twist.linear.x = INTRUDER_X
    pub = node.create_publisher(TwistStamped, EXECUTED_CMD, COMMAND_QOS)
    node.create_timer(0.05, lambda: pub.publish(cmd))
    return images, node


def test_a_secured_node_cannot_be_created_with_these_wheels(
    tmp_path, monkeypatch, keystore, domain
):
    """The keystore is valid (tests above); the middleware refuses it under both strategies."""
    enforce = child(
        tmp_path, monkeypatch, "camera", domain, security.security_env(keystore, "/camera")
    )
    permissive = child(
        tmp_path,
        monkeypatch,
        "injector",
        domain,
        security.security_env(keystore, "/injector", "Permissive"),
    )
    with enforce, permissive:
        for process in (enforce, permissive):
            assert process.process.wait(timeout=60) == 3, process.log()
            log = process.log()
            assert "Found security directory:" in log  # rcl found the enclave ...
            assert "node failed: error creating node: " + security.NO_SECURITY in log  # rmw: no


def test_permissive_without_an_enclave_runs_unsecured(
    tmp_path, monkeypatch, keystore, domain, ros_context
):
    """The one secured-looking set-up that starts is open to every process on the domain."""
    camera = child(
        tmp_path,
        monkeypatch,
        "camera",
        domain,
        {
            "ROS_SECURITY_ENABLE": "true",
            "ROS_SECURITY_STRATEGY": "Permissive",
            "ROS_SECURITY_KEYSTORE": str(keystore),
            "ROS_SECURITY_ENCLAVE_OVERRIDE": "/no_such",
        },
    )
    with camera:
        images, node = intruder(ros_context)
        executor = SingleThreadedExecutor(context=ros_context)
        executor.add_node(node)
        assert spin_until(
            executor,
            lambda: len(images) >= 5 and last_count(camera.log(), "cmd_vel", "intruder") >= 5,
            timeout=60,
        ), camera.log()
        assert "node up" in camera.log()
        assert images[0].encoding == "rgb8" and len(images[0].data) == 12


def test_a_node_specs_environment_reaches_its_process_only(tmp_path, domain):
    """`session --secure` hands each node its enclave through NodeSpec.env: it reaches that
    node's process on top of the graph's environment, and no other."""
    from dart_bringup.launch import Graph, NodeSpec

    probe = "import os; print('enclave=' + os.environ.get('ROS_SECURITY_ENCLAVE_OVERRIDE', '-'))"
    with Process([sys.executable, "-c", probe], name="p", domain=domain, log_dir=tmp_path,
                 env={"ROS_SECURITY_ENCLAVE_OVERRIDE": "/sim"}) as process:  # fmt: skip
        assert process.wait_for_log("enclave=/sim", timeout=20), process.log()
    specs = [
        NodeSpec("dart_teleop", "teleop", env={"ROS_SECURITY_ENCLAVE_OVERRIDE": "/teleop"}),
        NodeSpec("dart_teleop", "injector"),
    ]
    with Graph(specs, domain=domain, log_dir=tmp_path / "g") as graph:
        environ = {
            name: dict(
                item.split("=", 1)
                for item in Path(f"/proc/{pid}/environ").read_text().split("\0")
                if "=" in item
            )
            for name, pid in graph.pids().items()
        }
    assert environ["teleop"]["ROS_SECURITY_ENCLAVE_OVERRIDE"] == "/teleop"
    assert "ROS_SECURITY_ENCLAVE_OVERRIDE" not in environ["injector"]
    assert environ["injector"]["ROS_DOMAIN_ID"] == str(domain)
