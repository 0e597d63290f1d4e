"""Point the ROS wheels' exported CMake include folders at this venv's own (idempotent).

The PyPI ROS wheels were built on another machine, and their exported CMake targets
(``share/<pkg>/cmake/export_<pkg>__rosidl_generator_pyExport.cmake``) name that
machine's Python include folder and numpy include folder in
``INTERFACE_INCLUDE_DIRECTORIES``. CMake refuses an imported target whose include
folder does not exist ("Imported target ... includes non-existent path"), so building
an interface package against the wheels fails. This rewrites every such folder that
does not exist here to the running interpreter's include folder and numpy's, inside
the venv only. Run it with the venv's python after every install of ROS wheels; on an
already fixed venv it changes nothing.
"""
from __future__ import annotations

import re
import sys
import sysconfig
from pathlib import Path

import numpy

PROPERTY = re.compile(r'(INTERFACE_INCLUDE_DIRECTORIES\s+")([^"]*)(")')


def fixed_dirs(dirs: list[str], python_inc: str, numpy_inc: str) -> list[str]:
    out = []
    for d in dirs:
        if "${" in d or Path(d).exists():
            out.append(d)  # generator expressions, prefix-relative paths, real folders
        elif "numpy" in d:
            out.append(numpy_inc)
        elif re.search(r"include/python3\.\d+$", d):
            out.append(python_inc)
        else:
            out.append(d)  # not ours to guess: CMake will name it if it matters
    # keep order, drop duplicates
    return list(dict.fromkeys(out))


def main() -> int:
    prefix = Path(sys.prefix)
    python_inc = sysconfig.get_paths()["include"]
    numpy_inc = numpy.get_include()
    changed = 0
    for f in sorted(prefix.glob("share/*/cmake/export_*Export.cmake")):
        text = f.read_text()

        def repl(m: re.Match[str]) -> str:
            dirs = m.group(2).split(";")
            return m.group(1) + ";".join(fixed_dirs(dirs, python_inc, numpy_inc)) + m.group(3)

        new = PROPERTY.sub(repl, text)
        if new != text:
            f.write_text(new)
            changed += 1
    print(f"fix_ros_cmake_paths: {changed} exported CMake file(s) rewritten "
          f"(python include {python_inc}, numpy include {numpy_inc})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
