from setuptools import find_packages, setup

package_name = "hsr_sim"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="DART teleop maintainers",
    maintainer_email="maintainers@dart-teleop.dev",
    description="MuJoCo simulated Toyota HSR grasping in clutter.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "sim = hsr_sim.sim_node:main",
            "snapshot = hsr_sim.snapshot:main",
        ],
        # The teleop's supervisor registry (dart_interface.supervisors).
        "dart_interface.supervisors": [
            "algorithmic = hsr_sim.supervisor:ExpertSource",
            "simulated = hsr_sim.human:SimulatedHuman",
        ],
    },
)
