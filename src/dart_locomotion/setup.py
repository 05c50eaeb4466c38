from setuptools import find_packages, setup

package_name = "dart_locomotion"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    package_data={package_name: ["supervisors/*.npz", "supervisors/*.json"]},
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="DART teleop maintainers",
    maintainer_email="maintainers@dart-teleop.dev",
    description="The paper's MuJoCo locomotion experiment: ARS supervisors and the protocol.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "locomotion = dart_locomotion.cli:main",
            "train_supervisor = dart_locomotion.ars_cli:main",
        ],
    },
)
