"""The pure cores must not import ROS (DESIGN.md): checked on the source and at import time."""
import ast
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
ROS_MODULES = {"rclpy", "rosidl_runtime_py", "builtin_interfaces", "std_msgs", "sensor_msgs", "geometry_msgs",
               "nav_msgs", "diagnostic_msgs", "rosgraph_msgs", "rcl_interfaces"}
CORE_FILES = sorted(REPO.glob("src/*/*/core/*.py"))


def test_there_are_cores():
    assert {p.parts[-4] for p in CORE_FILES} == {"ll_sensors", "ll_sim", "ll_fusion", "ll_control"}


def test_no_ros_import_in_core_source():
    offenders = []
    for path in CORE_FILES:
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            offenders += [f"{path.relative_to(REPO)}: {n}" for n in names if n.split(".")[0] in ROS_MODULES]
    assert not offenders, offenders


def test_importing_every_core_loads_no_ros():
    mods = [".".join(p.relative_to(p.parents[2]).with_suffix("").parts) for p in CORE_FILES
            if p.name != "__init__.py"]
    code = ("import sys\n" + "".join(f"import {m}\n" for m in mods) +
            f"bad = sorted(m for m in sys.modules if m.split('.')[0] in {sorted(ROS_MODULES)!r})\n"
            "assert not bad, bad\n")
    paths = ":".join(str(REPO / "src" / p) for p in ("ll_sensors", "ll_sim", "ll_fusion", "ll_control"))
    subprocess.run([sys.executable, "-c", code], check=True, env={"PYTHONPATH": paths, "PATH": "/usr/bin:/bin"})
