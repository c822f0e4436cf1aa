import sys
from glob import glob
from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "ll_description"
NODES = []

# The environment hook (colcon.pkg): `source install/setup.bash` also puts the Python environment
# that built the workspace (a venv with pip's ROS 2 wheels) on AMENT_PREFIX_PATH and PATH, so that
# ament_index finds sensor_msgs & co. next to our packages. Empty on a ROS machine (no venv).
Path("hook").mkdir(exist_ok=True)
_env = Path(sys.executable).parent.parent  # the venv of the Python that builds
_lines = []
if (_env / "pyvenv.cfg").is_file():
    _lines = [f"prepend-non-duplicate;AMENT_PREFIX_PATH;{_env}", f"prepend-non-duplicate;PATH;{_env}/bin"]
Path("hook/python_env.dsv").write_text("".join(line + "\n" for line in _lines))

setup(
    name=PACKAGE,
    version="0.2.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.xml")),
        (f"share/{PACKAGE}/hook", ["hook/python_env.dsv"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="CephaloBot developers",
    maintainer_email="cephalobot@example.com",
    description=Path("package.xml").read_text().split("<description>")[1].split("</description>")[0],
    license="Apache-2.0",
    entry_points={"console_scripts": NODES},
)
