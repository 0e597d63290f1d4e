"""bipgait sweep's input checks (issue 15): bad --vary paths, ranges and variants are refused
with a message that says what is valid, before anything is written or solved."""
import os
import subprocess
import sys

import pytest

from bipgait_ros.resources import packaged_robot_file
from bipgait_ros.studies.sweep import plan_study
from bipgait_ros.studies.variants import StudyError, numeric_fields


def _plan(tmp_path, vary, speeds="0.9,1.0"):
    return plan_study(packaged_robot_file(), vary, speeds, tmp_path / "out")


def test_the_numeric_fields_are_the_robot_files_by_dotted_path():
    import yaml

    fields = numeric_fields(yaml.safe_load(packaged_robot_file().read_text()))
    assert fields["links.trunk.mass"] == 66.11
    assert fields["links.thigh.length"] == 0.41
    assert fields["links.trunk.com.0"] == 0.391
    assert fields["limits.knee.1"] == -0.01
    assert fields["criterion.torque_weights.5"] == 1.0
    assert "name" not in fields and "links.trunk.com" not in fields  # not numbers


def test_variants_are_the_product_of_the_varied_fields(tmp_path):
    study = _plan(tmp_path, ["links.trunk.mass=56:86:10", "links.thigh.length=0.36:0.46:0.05"],
                  "0.2:1.6:0.1")
    assert [v.values for v in study.varies] == [(56.0, 66.0, 76.0, 86.0), (0.36, 0.41, 0.46)]
    assert len(study.variants) == 12 and len(study.speeds) == 15
    assert study.start_speed == pytest.approx(0.9)  # the middle speed
    v = study.variants[-1]
    assert dict(v.params) == {"links.trunk.mass": 86.0, "links.thigh.length": 0.46}
    assert v.robot.trunk.mass == 86.0 and v.robot.thigh.length == 0.46
    assert v.robot.shin.length == 0.41  # the rest as in the robot file
    assert len({x.robot_sha256 for x in study.variants}) == 12
    assert not (tmp_path / "out").exists()  # planning writes nothing


@pytest.mark.parametrize("vary, expected", [
    (["links.trunk.weight=50:60:10"], "not a numeric field of the robot file; valid paths: gravity, "
                                      "links.trunk.length, links.trunk.mass"),
    (["name=1,2"], "'name' is not a numeric field"),
    (["links.trunk.com=0.3,0.4"], "'links.trunk.com' is not a numeric field"),
    (["links.trunk.mass"], "give PATH=START:STOP:STEP or PATH=V1,V2"),
    (["links.trunk.mass=86:56:10"], "give START:STOP:STEP with STEP > 0 and STOP >= START"),
    (["links.trunk.mass=56:86:0"], "STEP > 0"),
    (["links.trunk.mass=56:heavy"], "or a comma-separated list of numbers"),
    (["links.trunk.mass=56,56"], "a value is listed twice"),
    (["links.trunk.mass=-10,60"], "links.trunk.mass must be a finite positive number, got -10.0"),
    (["links.thigh.mass=60"], "links.thigh: inertia about the joint 1.02 is smaller than"),
    (["limits.knee.1=0.1"], "limits.knee upper bound must be < 0"),
    (["links.trunk.mass=60", "links.trunk.mass=70"], "names links.trunk.mass more than once"),
    ([], "give at least one --vary"),
])
def test_bad_vary_is_refused_with_what_is_valid(tmp_path, vary, expected):
    with pytest.raises(StudyError, match=None) as info:
        _plan(tmp_path, vary)
    assert expected in str(info.value)
    assert not (tmp_path / "out").exists()


def test_bad_speeds_are_refused(tmp_path):
    for speeds, expected in (("1.0:0.5:0.1", "--speeds"), ("0,0.5", "must be positive"),
                             ("0.5,0.5001", "at least 1 mm/s")):
        with pytest.raises(StudyError) as info:
            _plan(tmp_path, ["links.trunk.mass=60"], speeds)
        assert expected in str(info.value)


def test_the_command_line_exits_2_with_the_message(tmp_path):
    env = dict(os.environ, OMP_NUM_THREADS="1")
    base = [sys.executable, "-m", "bipgait_ros.cli", "sweep", "--speeds", "0.9,1.0", "--out", str(tmp_path / "o")]
    done = subprocess.run(base + ["--vary", "links.trunk.mas=60"], capture_output=True, text=True,
                          env=env, timeout=120)
    assert done.returncode == 2
    assert "'links.trunk.mas' is not a numeric field" in done.stderr and "links.trunk.mass" in done.stderr
    done = subprocess.run(base + ["--vary", "links.trunk.mass=60", "--vary", "ground.friction=0.5",
                                  "--heatmap-speed", "1.3"], capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 2 and "--heatmap-speed 1.3: must be one of the --speeds (0.9, 1)" in done.stderr
    done = subprocess.run(base + ["--vary", "links.trunk.mass=60", "--heatmap-speed", "0.9"],
                          capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 2 and "the heat map is drawn over two varied fields" in done.stderr
    assert not (tmp_path / "o").exists()


def test_progress_is_a_line_per_settled_speed_on_a_terminal_and_quiet_otherwise(tmp_path):
    import io

    from bipgait_ros.studies.sweep import Progress

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    study = _plan(tmp_path, ["links.trunk.mass=60,70"])
    event = (0.0, {"variant": "links.trunk.mass=60", "speed": 0.9, "verified": True, "failure": "",
                   "solve_time_s": 2.25, "settled": 1, "total": 2, "worker": "tcp://127.0.0.1:4000"})
    tty, pipe = Terminal(), io.StringIO()
    for stream in (tty, pipe):
        progress = Progress(study, stream)
        progress.event(event)
        progress.say("summary", always=True)
    assert tty.getvalue() == ("  links.trunk.mass=60: 0.900 m/s verified, 2.2 s [1/2 of this variant] "
                              "on tcp://127.0.0.1:4000\nsummary\n")
    assert pipe.getvalue() == "summary\n"
