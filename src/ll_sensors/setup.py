from glob import glob

from setuptools import find_packages, setup

PACKAGE = "ll_sensors"
NODES = ["recorder = ll_sensors.nodes.recorder:main", "recover_bag = ll_sensors.nodes.recover_bag:main",
         "replay = ll_sensors.nodes.replay:main", "module_driver = ll_sensors.nodes.module_driver:main"]

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="CephaloBot developers",
    maintainer_email="cephalobot@example.com",
    description=open("package.xml").read().split("<description>")[1].split("</description>")[0],
    license="Apache-2.0",
    entry_points={"console_scripts": NODES},
)
