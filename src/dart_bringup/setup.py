from glob import glob

from setuptools import find_packages, setup

package_name = "dart_bringup"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        # The protocol's YAML: read through the Python package (dart_bringup.config), also
        # installed where ROS tools look for a package's config.
        ("share/" + package_name + "/config", glob(package_name + "/config/*.yaml")),
    ],
    package_data={package_name: ["config/*.yaml"]},
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="DART teleop maintainers",
    maintainer_email="maintainers@dart-teleop.dev",
    description="Launching DART teleop graphs: processes, drivers, protocol configs, entry points.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "collect = dart_bringup.collect:main",
            "evaluate = dart_bringup.evaluate:main",
            "experiment = dart_bringup.experiment:main",
            "pretrain = dart_bringup.pretrain:main",
            "foxglove = dart_bringup.foxglove:main",
            "report = dart_bringup.report:main",
            "screen = dart_bringup.screen:main",
            "session = dart_bringup.session:main",
            # The paper's locomotion experiment (Sec. 5.1), in its own package.
            "locomotion = dart_locomotion.cli:main",
        ],
    },
)
