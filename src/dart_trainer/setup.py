from setuptools import find_packages, setup

package_name = "dart_trainer"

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
    description="DART noise estimation, policy training and bag replay.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "replay = dart_teleop.replay:main",  # the bag layer lives in dart_teleop
            "train = dart_trainer.offline:main",
            "policy = dart_trainer.policy:main",
            "trainer = dart_trainer.trainer:main",
            "export = dart_trainer.export.cli:main",
        ],
    },
)
