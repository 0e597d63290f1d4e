"""The layering rule: nothing below the ROS layer imports rclpy (ARCHITECTURE.md).

``bipgait_ros.model``, ``.gait``, ``.export``, ``.service``, ``.studies`` and ``.sim`` must work where ROS is
not installed, and the command line imports rclpy only inside its ROS subcommands.
"""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
ROS_FREE = ["model", "gait", "export", "service", "studies", "sim"]
# Modules a ROS-free layer must not import: rclpy itself and the ROS layer above it.
FORBIDDEN = ("rclpy", "bipgait_ros.ros")


def _imports(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(), filename=str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.lineno, node.module))
        elif (isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(
                node.func, "id", "")) in ("import_module", "__import__") and node.args
              and isinstance(node.args[0], ast.Constant)
              and isinstance(node.args[0].value, str)):
            out.append((node.lineno, node.args[0].value))
    return out


def _forbidden(module: str) -> bool:
    return any(module == f or module.startswith(f + ".") for f in FORBIDDEN)


@pytest.mark.parametrize("layer", ROS_FREE)
def test_layer_source_never_imports_rclpy(layer):
    folder = REPO / "bipgait_ros" / layer
    if not folder.is_dir():
        pytest.skip(f"bipgait_ros/{layer} does not exist yet")
    offenders = [
        f"{path.relative_to(REPO)}:{line}: import {module}"
        for path in sorted(folder.rglob("*.py"))
        for line, module in _imports(path)
        if _forbidden(module)
    ]
    assert not offenders, "ROS-free layer imports ROS:\n" + "\n".join(offenders)


def test_cli_module_imports_rclpy_only_lazily():
    top_level = [
        module for line, module in _imports_top_level(REPO / "bipgait_ros" / "cli.py")
        if _forbidden(module)
    ]
    assert not top_level


def _imports_top_level(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text())
    out = []
    for node in tree.body:
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.append((node.lineno, node.module))
    return out


def test_importing_the_ros_free_layers_loads_no_rclpy():
    present = [f"bipgait_ros.{name}" for name in ROS_FREE
               if (REPO / "bipgait_ros" / name / "__init__.py").is_file()]
    code = (
        "import sys\n"
        f"for m in {present + ['bipgait_ros.cli']!r}:\n"
        "    __import__(m)\n"
        "print(sorted(k for k in sys.modules if k == 'rclpy' or k.startswith('rclpy.')))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]", done.stdout


def test_cli_help_runs_without_ros():
    code = ("import sys; sys.modules['rclpy'] = None\n"  # make any rclpy import fail
            "from bipgait_ros.cli import main\n"
            "try:\n    main(['--help'])\nexcept SystemExit as e:\n    sys.exit(e.code)\n")
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert "request" in done.stdout
