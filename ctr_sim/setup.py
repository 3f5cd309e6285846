"""ament_python package ctr_sim; also installs with pip (see the top-level Makefile)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "ctr_sim"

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
    install_requires=['numpy', 'numba', 'scipy', 'ctr_description'],
    zip_safe=False,
    maintainer="CTR stack maintainers",
    maintainer_email="ctr-stack@example.org",
    description="Kinematic models of concentric tube robots, the simulated-robot node and the forward-kinematics node.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "sim_node = ctr_sim.sim_node:main",
            "fk_node = ctr_sim.fk_node:main",
            "ctr-robot = ctr_sim.robot_cli:main",
            "ctr-sim-demo = ctr_sim.demo:main",
        ],
    },
)
