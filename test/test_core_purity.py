"""The pure cores must not import ROS (DESIGN.md): checked on the source and at import time. The vehicle
description lives in ll_description only, and nothing imports it from elsewhere."""

import ast
import subprocess
import sys
from pathlib import Path

from conftest import PACKAGES, REPO

ROS_MODULES = {
    "rclpy",
    "rosidl_runtime_py",
    "builtin_interfaces",
    "std_msgs",
    "sensor_msgs",
    "geometry_msgs",
    "nav_msgs",
    "diagnostic_msgs",
    "rosgraph_msgs",
    "rcl_interfaces",
}
CORE_FILES = sorted(REPO.glob("src/*/*/core/*.py"))


def test_there_are_cores():
    assert {p.parts[-4] for p in CORE_FILES} == {
        "ll_description",
        "ll_sensors",
        "ll_sim",
        "ll_fusion",
        "ll_control",
        "ll_recording",
        "ll_thrusters",
        "ll_viz",
    }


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
    mods = [".".join(p.relative_to(p.parents[2]).with_suffix("").parts) for p in CORE_FILES if p.name != "__init__.py"]
    code = (
        "import sys\n"
        + "".join(f"import {m}\n" for m in mods)
        + f"bad = sorted(m for m in sys.modules if m.split('.')[0] in {sorted(ROS_MODULES)!r})\n"
        "assert not bad, bad\n"
    )
    paths = ":".join(str(REPO / "src" / p) for p in PACKAGES)
    subprocess.run([sys.executable, "-c", code], check=True, env={"PYTHONPATH": paths, "PATH": "/usr/bin:/bin"})


def _imported_modules(path: Path) -> list[str]:
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.append(node.module)
    return out


def test_the_vehicle_description_is_imported_from_ll_description_only():
    files = sorted(REPO.glob("src/**/*.py")) + sorted(REPO.glob("scripts/*.py")) + sorted(REPO.glob("test/*.py"))
    offenders = [
        f"{p.relative_to(REPO)}: {m}"
        for p in files
        for m in _imported_modules(p)
        if m.startswith(("ll_sensors.core.vehicle", "ll_sensors.core.frames", "ll_sensors.ros_util", "ll_sensors.bag"))
    ]
    assert not offenders, offenders
    assert not list(REPO.glob("src/*/*/core/vehicle.py"))[1:], "one vehicle loader"
    assert [p.relative_to(REPO).as_posix() for p in REPO.glob("src/*/config/cephalobot.yaml")] == [
        "src/ll_description/config/cephalobot.yaml"
    ]


def test_each_shared_physical_formula_is_written_once():
    """White's drag law, the hull drag constants and the reading variance live in
    ll_description/core/physics.py; any other source that spells them out is a second copy."""
    signatures = {
        "White's law": "(-2.0 / 3.0)",
        "White's law, V|V| form": "(2.0 / 3.0)",
        "quantization variance": "/ 12.0",
        "axial drag": "surge_drag_coefficient *",
        "cross-flow drag": "crossflow_drag_factor *",
    }
    home = REPO / "src" / "ll_description" / "ll_description" / "core" / "physics.py"
    for what, text in signatures.items():
        where = [
            p.relative_to(REPO).as_posix()
            for p in sorted(REPO.glob("src/**/*.py")) + sorted(REPO.glob("scripts/**/*.py"))
            if text in p.read_text()
        ]
        assert where == [home.relative_to(REPO).as_posix()], (what, where)
