from glob import glob

from setuptools import find_packages, setup

package_name = "dart_teleop"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        # Controller layouts for the joy source: --params-file share/dart_teleop/config/NAME.yaml
        ("share/" + package_name + "/config", glob(package_name + "/config/*.yaml")),
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    package_data={package_name: ["config/*.yaml", "console/static/*"]},
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="DART teleop maintainers",
    maintainer_email="maintainers@dart-teleop.dev",
    description="Supervisor input, noise injection and recording for DART.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "injector = dart_teleop.injector:main",
            "teleop = dart_teleop.teleop:main",
            "recorder = dart_teleop.recorder:main",
            "replay = dart_teleop.replay:main",
            "joy = dart_teleop.joy_node:main",
            "console = dart_teleop.console.node:main",
        ],
        # Human supervisor sources (dart_interface.supervisors); hsr_sim registers its own.
        "dart_interface.supervisors": [
            "keyboard = dart_teleop.keyboard:KeyboardSource",
            "joy = dart_teleop.joy:JoySource",
            "console = dart_teleop.console.source:ConsoleSource",
        ],
    },
)
