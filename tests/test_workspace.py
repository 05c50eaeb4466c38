"""The workspace a fresh clone sets up: packages, `ros2 run`, env.sh, idempotent set-up."""

import ast
import os
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = (
    "dart_interface",
    "dart_teleop",
    "dart_trainer",
    "hsr_sim",
    "dart_bringup",
    "dart_locomotion",
)
INSTALL = ROOT / "ros2_ws" / "install"


def console_scripts(package: str) -> dict[str, str]:
    """name -> module:function of the package's console scripts, read from setup.py without
    running it (other entry-point groups, such as the supervisor registry, are left out)."""
    tree = ast.parse((ROOT / "src" / package / "setup.py").read_text())
    scripts = {}
    for node in ast.walk(tree):
        if not isinstance(node, ast.Dict):
            continue
        for key, value in zip(node.keys, node.values, strict=True):
            if isinstance(key, ast.Constant) and key.value == "console_scripts":
                for item in value.elts:
                    name, target = (s.strip() for s in item.value.split("="))
                    scripts[name] = target
    return scripts


@pytest.mark.parametrize("package", PACKAGES)
def test_package_is_a_valid_ament_python_package(package):
    src = ROOT / "src" / package
    xml = ET.parse(src / "package.xml").getroot()
    assert xml.get("format") == "3"
    assert xml.findtext("name") == package
    assert xml.find("export/build_type").text == "ament_python"
    email = xml.find("maintainer").get("email")
    assert re.fullmatch(r"[\w.+-]+@[\w-]+(\.[\w-]+)+", email), email
    assert (src / "resource" / package).is_file()
    assert f"install_scripts=$base/lib/{package}" in (src / "setup.cfg").read_text()
    assert (
        INSTALL / package / "share" / "ament_index" / "resource_index" / "packages" / package
    ).exists()


@pytest.mark.parametrize("package", PACKAGES)
def test_every_registered_executable_is_installed_where_ros2_run_looks(package):
    for name, target in console_scripts(package).items():
        exe = INSTALL / package / "lib" / package / name
        assert exe.is_file() and os.access(exe, os.X_OK), exe
        module, function = target.split(":")
        owner = module.split(".")[0]  # replay lives in dart_teleop's bag layer
        path = ROOT / "src" / owner / (module.replace(".", "/") + ".py")
        assert re.search(rf"^def {function}\(", path.read_text(), re.M), target


def run(cmd, **kwargs):
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, **kwargs)


def test_minimal_ros2_says_what_it_is_and_resolves_through_the_ament_index():
    help_text = run(["ros2", "--help"]).stdout
    assert "dart_teleop's minimal ros2" in help_text and "  topic" in help_text
    missing = run(["ros2", "run", "dart_teleop", "nope"])
    assert missing.returncode != 0 and "has: [" in missing.stderr and "'injector'" in missing.stderr
    assert "Package 'nopkg' not found" in run(["ros2", "run", "nopkg", "x"]).stderr
    prefix = run(["ros2", "run", "--prefix", "echo", "dart_teleop", "injector", "--ros-args"])
    assert prefix.stdout.strip() == f"{INSTALL}/dart_teleop/lib/dart_teleop/injector --ros-args"


@pytest.mark.parametrize("shell", ["bash", "zsh"])
def test_env_sh_activates_venv_and_overlay_from_any_directory(shell, tmp_path):
    clean = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "AMENT_PREFIX_PATH")}
    clean["PATH"] = "/usr/local/bin:/usr/bin:/bin"
    script = (
        f"source {ROOT}/launch_scripts/env.sh && command -v ros2 && "
        "python -c 'import dart_teleop.injector, sys; print(sys.prefix)'"
    )
    out = run([shell, "-c", script], cwd=tmp_path, env=clean)
    assert out.returncode == 0, out.stderr
    ros2, prefix = out.stdout.split()
    assert ros2 == f"{ROOT}/.venv/bin/ros2"
    assert prefix == f"{ROOT}/.venv"


def test_install_ros2_never_replaces_a_real_one(tmp_path):
    venv = tmp_path / "venv"
    (venv / "bin").mkdir(parents=True)
    (venv / "bin" / "python").symlink_to(ROOT / ".venv" / "bin" / "python")
    base_path = f"{venv}/bin:/usr/bin:/bin"
    install = [str(ROOT / "launch_scripts" / "install_ros2.sh"), str(venv)]

    out = run(install, env={"PATH": base_path})
    assert "installed the minimal ros2" in out.stdout
    shim = (venv / "bin" / "ros2").read_text()
    assert shim.startswith(f"#!{venv}/bin/python\n") and "dart_teleop minimal ros2" in shim
    assert run(install, env={"PATH": base_path}).stdout == ""  # nothing to do the second time

    other_checkout = tmp_path / "other" / "bin"  # another clone's stand-in is not a real ros2
    other_checkout.mkdir(parents=True)
    (other_checkout / "ros2").write_text(shim)
    (other_checkout / "ros2").chmod(0o755)
    out = run(install, env={"PATH": f"{other_checkout}:{base_path}"})
    assert out.stdout == "" and (venv / "bin" / "ros2").read_text() == shim

    real_dir = tmp_path / "opt_ros"  # a real ros2 elsewhere on PATH wins, ours is removed
    real_dir.mkdir()
    (real_dir / "ros2").write_text("#!/bin/sh\necho real\n")
    (real_dir / "ros2").chmod(0o755)
    out = run(install, env={"PATH": f"{base_path}:{real_dir}"})
    assert "using the real ros2" in out.stdout and not (venv / "bin" / "ros2").exists()

    (venv / "bin" / "ros2").write_text("#!/bin/sh\necho somebody else's\n")  # not ours: kept
    out = run(install, env={"PATH": base_path})
    assert "keeping" in out.stdout
    assert "somebody else's" in (venv / "bin" / "ros2").read_text()


def test_second_setup_does_nothing_but_check():
    out = run([str(ROOT / "launch_scripts" / "setup.sh")], cwd=ROOT)
    assert out.returncode == 0, out.stdout + out.stderr
    assert out.stdout.strip().splitlines() == ["setup: ready"], out.stdout


@pytest.mark.parametrize(("code", "kept"), [(0, False), (3, True)])
def test_a_process_without_log_dir_keeps_its_log_only_when_it_fails(code, kept):
    from dart_bringup.launch import Process

    command = [sys.executable, "-c", f"print('hello'); raise SystemExit({code})"]
    with Process(command, name="probe", domain=0) as process:
        process.process.wait(20)
        assert "hello" in process.log()
    assert process.log_path.exists() == kept
    if kept:
        shutil.rmtree(process.log_path.parent)


def test_a_process_left_by_an_exception_keeps_its_log():
    from dart_bringup.launch import Process

    with (
        pytest.raises(RuntimeError),
        Process([sys.executable, "-c", "pass"], name="probe", domain=0) as process,
    ):
        process.process.wait(20)
        raise RuntimeError("the caller failed")
    assert process.log_path.exists()
    shutil.rmtree(process.log_path.parent)
