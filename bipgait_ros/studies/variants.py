"""Robot variants of a design study: numeric fields of the robot file varied by dotted path.

``--vary links.trunk.mass=56:86:10`` names a numeric field of the robot file
(``config/bip.yaml``) by its path of keys, list elements by their index
(``links.trunk.com.0``, ``limits.knee.1``, ``criterion.torque_weights.3``), and the values
it takes (``START:STOP:STEP`` inclusive, or a comma list). A study is the product of its
varied fields; each variant is the base file with those fields replaced, written out as
a robot file of its own and validated by :func:`bipgait_ros.model.robot.robot_from_bytes`
exactly as the robot file itself, so that a variant the solver would refuse is refused
before anything is solved.
"""
from __future__ import annotations

import copy
import itertools
import re
from dataclasses import dataclass

import yaml

from bipgait_ros.gait.atlas import parse_range
from bipgait_ros.model.robot import RobotConfigError, RobotParams, robot_from_bytes


class StudyError(ValueError):
    """A design study that cannot run: ``str()`` says what is wrong and what is valid."""


def numeric_fields(data, prefix: str = "") -> dict[str, float]:
    """Every numeric field of a parsed robot file: {dotted path: value}."""
    items = data.items() if isinstance(data, dict) else enumerate(data) if isinstance(data, list) else ()
    out = {}
    for key, value in items:
        path = f"{prefix}{key}"
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            out[path] = float(value)
        else:
            out.update(numeric_fields(value, path + "."))
    return out


@dataclass(frozen=True)
class Vary:
    """One ``--vary PATH=VALUES``: a numeric field and the values it takes."""

    path: str
    values: tuple[float, ...]

    @property
    def spec(self) -> str:
        return f"{self.path}=" + ",".join(f"{v:g}" for v in self.values)


def parse_vary(spec: str, base: dict) -> Vary:
    """``'links.trunk.mass=56:86:10'`` -> Vary; :class:`StudyError` naming the valid paths."""
    path, sep, values = spec.partition("=")
    path = path.strip()
    if not sep or not path or not values.strip():
        raise StudyError(f"--vary {spec!r}: give PATH=START:STOP:STEP or PATH=V1,V2,... "
                         "(e.g. links.trunk.mass=56:86:10)")
    fields = numeric_fields(base)
    if path not in fields:
        raise StudyError(f"--vary {spec!r}: {path!r} is not a numeric field of the robot file; "
                         "valid paths: " + ", ".join(fields))
    try:
        parsed = parse_range(values.strip(), f"--vary {path}")
    except ValueError as exc:
        raise StudyError(str(exc)) from None
    if len(set(parsed)) != len(parsed):
        raise StudyError(f"--vary {spec!r}: a value is listed twice")
    return Vary(path, tuple(parsed))


def _set(data, path: str, value: float) -> None:
    *parents, last = path.split(".")
    for key in parents:
        data = data[int(key)] if isinstance(data, list) else data[key]
    if isinstance(data, list):
        data[int(last)] = value
    else:
        data[last] = value


@dataclass(frozen=True)
class Variant:
    """One robot of the study: its varied values, its robot file and what that file loads to."""

    params: tuple[tuple[str, float], ...]   # (dotted path, value) in --vary order
    robot_text: str
    robot: RobotParams

    @property
    def robot_sha256(self) -> str:
        return self.robot.source_sha256

    @property
    def name(self) -> str:
        """A folder name readable by a person: ``links.trunk.mass=56__links.thigh.length=0.36``."""
        name = "__".join(f"{p}={v:g}" for p, v in self.params) or "base"
        return re.sub(r"[^A-Za-z0-9._=+-]", "_", name)


def variant_text(base: dict, params, base_name: str) -> str:
    data = copy.deepcopy(base)
    for path, value in params:
        _set(data, path, value)
    header = (f"# Variant of the robot {base_name!r} for a bipgait design study (bipgait sweep):\n"
              + "".join(f"#   {p} = {v:g}\n" for p, v in params)
              + "# Use this file as the node's robot_file to serve this variant's gaits.\n")
    return header + yaml.safe_dump(data, sort_keys=False, default_flow_style=None)


def make_variants(base_text: str, specs: list[str]) -> tuple[list[Vary], list[Variant]]:
    """The study's varied fields and every combination of their values, each validated."""
    try:
        base = yaml.safe_load(base_text)
    except yaml.YAMLError as exc:
        raise StudyError(f"the robot file is not valid YAML: {exc}") from None
    if not isinstance(base, dict):
        raise StudyError("the robot file must hold a mapping at the top level")
    varies = [parse_vary(s, base) for s in specs]
    paths = [v.path for v in varies]
    twice = sorted({p for p in paths if paths.count(p) > 1})
    if twice:
        raise StudyError(f"--vary names {', '.join(twice)} more than once; give each field once")
    base_name = str(base.get("name", "robot"))
    variants = []
    for values in itertools.product(*(v.values for v in varies)):
        params = tuple(zip(paths, values))
        text = variant_text(base, params, base_name)
        try:
            robot = robot_from_bytes(text.encode(), "variant " + ", ".join(f"{p}={v:g}" for p, v in params))
        except RobotConfigError as exc:
            raise StudyError(f"a variant is not a valid robot: {exc}; narrow the --vary range") from None
        variants.append(Variant(params, text, robot))
    names = [v.name for v in variants]
    if len(set(names)) != len(names):  # values equal to %g's 6 digits
        raise StudyError("two variants print the same (values closer than 6 significant digits); "
                         "space the --vary values further apart")
    return varies, variants

