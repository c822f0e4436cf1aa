from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "ll_viz"
NODES = ["live_view = ll_viz.nodes.live_view:main"]

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", ["config/cephalobot.foxglove-layout.json"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="CephaloBot developers",
    maintainer_email="cephalobot@example.com",
    description=Path("package.xml").read_text().split("<description>")[1].split("</description>")[0],
    license="Apache-2.0",
    entry_points={"console_scripts": NODES},
)
