"""The workspace as a ROS user meets it: `source ros2_ws/install/setup.bash` gives an environment in
which ament_index finds our packages and the interface packages, and every package.xml declares
what the package's Python imports."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

from conftest import PACKAGES, REPO

# import name -> rosdep key (ours and ROS packages: their own name)
THIRD_PARTY = {
    "numpy": "python3-numpy",
    "numba": "python3-numba",
    "yaml": "python3-yaml",
    "serial": "python3-serial",
    "scipy": "python3-scipy",
    "xarray": "python3-xarray",
    "pyproj": "python3-pyproj",
    "mcap": "python3-mcap-pip",
    "rosbags": "python3-rosbags-pip",
    "matplotlib": "python3-matplotlib",
    "PIL": "python3-pil",
    "dask": "python3-dask",
    "distributed": "python3-distributed",
    "cosmic_ray": "python3-cosmic-ray-pip",
    "foxglove": "python3-foxglove-sdk-pip",
    "websockets": "python3-websockets-pip",
}
ROS = {
    "rclpy",
    "rcl_interfaces",
    "builtin_interfaces",
    "diagnostic_msgs",
    "geometry_msgs",
    "nav_msgs",
    "sensor_msgs",
    "rosgraph_msgs",
    "std_msgs",
    "std_srvs",
    "visualization_msgs",
    "ament_index_python",
}


def test_setup_bash_gives_the_ament_index_of_ours_and_the_interfaces():
    code = (
        "from ament_index_python.packages import get_package_share_directory as g; "
        "print(g('sensor_msgs')); print(g('ll_bringup')); import rclpy, sensor_msgs.msg"
    )
    env = {"HOME": os.environ.get("HOME", "/root"), "PATH": "/usr/bin:/bin"}
    r = subprocess.run(
        ["bash", "-c", f'source {REPO}/ros2_ws/install/setup.bash && python3 -c "{code}"'],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    sensor_share, bringup_share = r.stdout.split()[:2]
    assert sensor_share == str(REPO / ".venv" / "share" / "sensor_msgs")
    assert bringup_share == str(REPO / "ros2_ws" / "install" / "ll_bringup" / "share" / "ll_bringup")


def _imports(pkg: str) -> set[str]:
    out = set()
    for path in (REPO / "src" / pkg / pkg).rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                out |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                out.add(node.module.split(".")[0])
    return out


@pytest.mark.parametrize("pkg", PACKAGES)
def test_package_xml_declares_every_import(pkg):
    root = ET.parse(REPO / "src" / pkg / "package.xml").getroot()
    assert root.findtext("name") == pkg
    deps = {e.text for e in root if e.tag in ("depend", "exec_depend")}
    needed = set()
    for mod in _imports(pkg) - {pkg}:
        if mod in THIRD_PARTY:
            needed.add(THIRD_PARTY[mod])
        elif mod in ROS or mod.startswith("ll_"):
            needed.add(mod)
        else:
            assert mod in sys.stdlib_module_names, f"{pkg} imports {mod}: add it to THIRD_PARTY and package.xml"
    assert needed <= deps, f"{pkg}/package.xml misses {sorted(needed - deps)}"


def test_the_tests_import_every_package_from_its_sources():
    """pytest.ini's pythonpath lists every package of src/, and no module edits the interpreter's
    module search path (an installed package needs none)."""
    import configparser

    ini = configparser.ConfigParser()
    ini.read(REPO / "pytest.ini")
    assert ini["pytest"]["pythonpath"].split() == [f"src/{p}" for p in PACKAGES]
    edits = [
        f"{p.relative_to(REPO)}:{node.lineno}"
        for top in ("src", "scripts", "test")
        for p in (REPO / top).rglob("*.py")
        for node in ast.walk(ast.parse(p.read_text()))
        if isinstance(node, ast.Attribute) and node.attr == "path" and getattr(node.value, "id", None) == "sys"
    ]
    assert not edits, edits
