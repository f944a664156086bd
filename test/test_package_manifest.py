"""package.xml against the code: every imported ROS package declared, every Python library keyed.

The imports are read from the source (ast), so a node that starts importing, say, nav_msgs fails
here until package.xml names it. Python libraries either carry their rosdep key (checked in
ros/rosdistro's rosdep/python.yaml when this table was written) or are listed as pip-only in a
comment of package.xml; requirements.txt holds only what the code, the bench or the tests import,
plus the build and test tools.
"""

from __future__ import annotations

import ast
import re
import sys
import xml.etree.ElementTree as ET
from collections.abc import Iterable
from pathlib import Path

from baxter_ctc import msgbuild

REPO = Path(__file__).resolve().parents[1]
MANIFEST = REPO / "package.xml"
CODE = [*sorted((REPO / "baxter_ctc").rglob("*.py")), REPO / "launch" / "baxter_ctc.launch.py"]

#: import name -> rosdep key (rosdistro: python3-* in rosdep/python.yaml; pinocchio is a ROS package)
ROSDEP_KEYS = {
    "numpy": "python3-numpy",
    "scipy": "python3-scipy",
    "yaml": "python3-yaml",
    "matplotlib": "python3-matplotlib",
    "tqdm": "python3-tqdm",
    "pinocchio": "pinocchio",
}
#: import name -> PyPI distribution, for libraries rosdistro has no key for
PIP_ONLY = {
    "mujoco": "mujoco",
    "osqp": "osqp",
    "qpsolvers": "qpsolvers",
    "mcap": "mcap",
    "mcap_ros2": "mcap-ros2-support",
    "distributed": "distributed",
    "pink": "pin-pink",
    "mink": "mink",
    "rosbags": "rosbags",
    "numba": "numba",  # python3-numba's Debian builds lag numpy; the pinned wheel matches numpy's pin
}
#: libraries used only when present (neither declared nor pinned)
OPTIONAL = {"pyinstrument"}  # bench --profile's sampling profiler; cProfile otherwise
#: ROS packages that are not installed in this venv, so the ament index cannot name them
ROS_NOT_INSTALLED_HERE = {"launch", "launch_ros", "baxter_core_msgs", *msgbuild.BOOTSTRAPPED}
#: pinned for the bench's mink peer (issue 12), whose import lands from another branch
PINNED_AHEAD = {"mink"}
#: requirements.txt entries that are tools, not imports
TOOLS = {"setuptools", "colcon-common-extensions", "pytest", "pytest-timeout", "cmake", "ruff"}  # ruff: the formatter and linter that test_style runs


def imports(paths: Iterable[Path]) -> dict[str, bool]:
    """Top-level modules imported -> True when every import of it is optional (try/except ImportError)."""
    found: dict[str, bool] = {}
    for path in paths:
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        optional_nodes: set[int] = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Try) and any(_catches_import_error(h) for h in node.handlers):
                optional_nodes.update(id(n) for stmt in node.body for n in ast.walk(stmt))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split(".")[0]
                found[top] = found.get(top, True) and id(node) in optional_nodes
    return found


def _catches_import_error(handler: ast.ExceptHandler) -> bool:
    names = [handler.type] if not isinstance(handler.type, ast.Tuple) else list(handler.type.elts)
    return any(
        isinstance(n, ast.Name) and n.id in ("ImportError", "ModuleNotFoundError", "Exception") for n in names
    )


def is_ros_package(name: str) -> bool:
    marker = Path(sys.prefix) / "share" / "ament_index" / "resource_index" / "packages" / name
    return marker.is_file() or name in ROS_NOT_INSTALLED_HERE


def declared() -> set[str]:
    root = ET.parse(MANIFEST).getroot()
    return {e.text.strip() for e in root.iter() if e.tag in ("exec_depend", "depend") and e.text}


def pip_only_comment() -> set[str]:
    text = MANIFEST.read_text()
    match = re.search(r"pip-only \(no rosdep key[^)]*\):\s*([^>]*?)-->", text, re.S)
    assert match, "package.xml lacks its pip-only comment"
    return {w.strip() for w in match.group(1).replace("\n", " ").split(",") if w.strip()}


def undeclared_ros_packages(paths: Iterable[Path]) -> set[str]:
    return {m for m in imports(paths) if m != "baxter_ctc" and is_ros_package(m)} - declared()


def test_every_imported_ros_package_is_an_exec_depend() -> None:
    assert undeclared_ros_packages(CODE) == set()
    ros_imported = {m for m in imports(CODE) if is_ros_package(m)}
    stale = {d for d in declared() if is_ros_package(d) and d != "pinocchio"} - ros_imported
    assert stale == set(), f"declared but never imported: {stale}"


def test_the_check_catches_an_undeclared_ros_import(tmp_path: Path) -> None:
    node = tmp_path / "odometry_node.py"
    node.write_text("import rclpy\nfrom nav_msgs.msg import Odometry\n")
    assert is_ros_package("nav_msgs")  # installed with the common interfaces
    assert undeclared_ros_packages([*CODE, node]) == {"nav_msgs"}


def test_python_libraries_have_their_rosdep_key_or_are_listed_pip_only() -> None:
    third_party = {
        m
        for m, optional in imports(CODE).items()
        if not optional and m not in sys.stdlib_module_names and m != "baxter_ctc" and not is_ros_package(m)
    }
    unknown = third_party - set(ROSDEP_KEYS) - set(PIP_ONLY) - OPTIONAL
    assert unknown == set(), f"add a rosdep key or a pip-only entry for {unknown}"
    keys = declared()
    assert {ROSDEP_KEYS[m] for m in third_party & set(ROSDEP_KEYS)} <= keys
    listed = pip_only_comment()
    assert {PIP_ONLY[m] for m in third_party & set(PIP_ONLY)} <= listed
    assert listed <= set(PIP_ONLY.values()), listed - set(PIP_ONLY.values())


def test_requirements_hold_only_what_is_imported_and_the_tools() -> None:
    used = imports([*CODE, *sorted((REPO / "test").rglob("*.py"))])
    distribution = {
        **PIP_ONLY,
        "pinocchio": "pin",
        "yaml": "PyYAML",
        "numpy": "numpy",
        "scipy": "scipy",
        "matplotlib": "matplotlib",
        "tqdm": "tqdm",
    }
    wanted = {distribution[m] for m in used if m in distribution} | PINNED_AHEAD
    for line in (REPO / "requirements.txt").read_text().splitlines():
        requirement = line.split("#", 1)[0].strip()
        if not requirement:
            continue
        name = re.split(r"[\[=<>]", requirement, maxsplit=1)[0]
        if name.startswith("ros-jazzy-") or name in TOOLS:
            continue
        assert name in wanted, f"requirements.txt pins {name}, which nothing imports"


def test_license_maintainer_and_description_are_real() -> None:
    root = ET.parse(MANIFEST).getroot()
    license_el = root.find("license")
    assert license_el is not None and license_el.text == "Apache-2.0"
    assert license_el.get("file") == "LICENSE"
    text = (REPO / "LICENSE").read_text()
    assert "Apache License" in text[:200] and "Version 2.0, January 2004" in text[:200]
    assert "END OF TERMS AND CONDITIONS" in text
    maintainer = root.find("maintainer")
    assert maintainer is not None
    email = maintainer.get("email", "")
    assert re.fullmatch(r"[^@\s]+@[^@\s]+\.[a-z]+", email) and not email.endswith(
        ("example.org", "example.com", "baxter-ctc.org")
    ), email
    description = " ".join(root.find("description").text.split())
    assert "computed-torque" not in description
    assert all(word in description for word in ("KC", "QP", "SQP", "constraints"))
