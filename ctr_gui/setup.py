"""ament_python package ctr_gui; also installs with pip (see the top-level Makefile)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "ctr_gui"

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
    install_requires=['numpy', 'matplotlib', 'PySide6-Essentials', 'ctr_description', 'ctr_sim'],
    zip_safe=False,
    maintainer="CTR stack maintainers",
    maintainer_email="ctr-stack@example.org",
    description="Qt slider and Cartesian-target GUI for concentric tube robots.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "gui_node = ctr_gui.gui_node:main",
        ],
    },
)
