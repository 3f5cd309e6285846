"""ament_python package ctr_teleop; also installs with pip (see the top-level Makefile)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "ctr_teleop"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={PACKAGE: ["*.yaml", "*/*.yaml", "*/*.zip", "*/*.json", "*/*/*"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/launch", glob("launch/*.py")),
        ("share/" + PACKAGE + "/config", glob("config/*.yaml")),
    ],
    install_requires=['numpy', 'scipy', 'PyYAML', 'mcap', 'ctr_description', 'ctr_sim'],
    zip_safe=False,
    maintainer="CTR stack maintainers",
    maintainer_email="ctr-stack@example.org",
    description="Teleoperation input nodes, clutch/scaling/workspace mapping, scripted target paths and session recording for concentric tube robots.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "haptic_node = ctr_teleop.haptic_node:main",
            "spacemouse_node = ctr_teleop.spacemouse_node:main",
            "keyboard_node = ctr_teleop.keyboard_node:main",
            "path_node = ctr_teleop.path_node:main",
            "record_node = ctr_teleop.record_node:main",
            "play_node = ctr_teleop.play_node:main",
            "ctr-bag = ctr_teleop.bags.cli:main",
        ],
    },
)
