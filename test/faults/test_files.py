"""Files and the command line, tried as a new user would: an output directory that
cannot be created, a bag whose metadata.yaml is garbage, a truncated .mcap; recovering
a truncated bag; a node whose recorded bag was cut short records it again instead of
serving it."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "export"))


def bipgait(venv_bin, env, *args):
    return subprocess.run([str(venv_bin / "bipgait"), *args], env=env, capture_output=True,
                          text=True, timeout=120)


def one_line(done, *words):
    """The run failed with one line on stderr holding ``words``, no traceback."""
    err = done.stderr.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    for w in words:
        assert str(w) in err, err


@pytest.fixture
def bag(tmp_path):
    """A 3-period bag of the synthetic gait (about 1 MB, several MCAP chunks' worth)."""
    from synthetic_gait import make_cycle

    from bipgait_ros.export import ros_convention as rc
    from bipgait_ros.export.bag import write_gait_bag

    return write_gait_bag(rc.ros_period_from_cycle(make_cycle()), tmp_path, "gait_test",
                          rate_hz=200.0, n_periods=3)


def test_solve_into_a_directory_that_cannot_be_created(tmp_path, venv_bin, ros_env):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    done = bipgait(venv_bin, ros_env, "solve", "--speed", "0.4", "--out", str(blocker / "out"))
    assert done.returncode == 2
    one_line(done, blocker / "out", "Not a directory")


def test_replay_of_a_bag_with_garbage_metadata(bag, venv_bin, ros_env):
    meta = bag / "metadata.yaml"
    for garbage in ("{{{ not: yaml ::", "- just\n- a list\n",
                    "rosbag2_bagfile_information:\n  storage_identifier: mcap\n"
                    "  relative_file_paths: [../../etc/passwd]\n"):
        meta.write_text(garbage)
        done = bipgait(venv_bin, ros_env, "replay", str(bag))
        assert done.returncode == 2, done.stderr
        one_line(done, meta)


def messages(path):
    """[(topic, log time, data)] of a bag or .mcap, in file order (mcap's own reader)."""
    from mcap.reader import make_reader

    from bipgait_ros.export.bag import bag_files

    out = []
    for f in bag_files(path):
        with open(f, "rb") as fh:
            out += [(c.topic, m.log_time, bytes(m.data))
                    for _, c, m in make_reader(fh).iter_messages(log_time_order=False)]
    return out


@pytest.mark.parametrize("keep", [0.02, 0.5, 0.97])
def test_truncated_mcap_is_refused_then_recovered(bag, keep, venv_bin, ros_env):
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    from bipgait_ros.export.bag import check_bag

    original = messages(bag)
    mcap = next(bag.glob("*.mcap"))
    data = mcap.read_bytes()
    cut = int(len(data) * keep)
    with open(mcap, "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    whole_chunks = [c for c in chunks if c.chunk_start_offset + c.chunk_length <= cut]
    mcap.write_bytes(data[:cut])  # a copy cut short, a crash
    for target in (bag, mcap):
        done = bipgait(venv_bin, ros_env, "replay", str(target))
        assert done.returncode == 2, done.stderr
        one_line(done, mcap, "truncated", "bipgait bag recover")
    done = bipgait(venv_bin, ros_env, "bag", "check", str(bag))
    assert done.returncode == 1
    one_line(done, mcap, "truncated")
    done = bipgait(venv_bin, ros_env, "bag", "recover", str(bag))
    assert done.returncode == 0, done.stderr
    out = bag.with_name(bag.name + "_recovered")
    kept = check_bag(out)  # whole: re-indexed, footer, counts as metadata.yaml says
    assert f"recovered {kept} messages into {out}" in done.stdout
    recovered = messages(out)
    assert len(recovered) == kept <= len(original)  # (a cut in the summary loses none)
    assert sorted(recovered) == sorted(original[:kept])  # a prefix, unchanged
    # every message of the chunks written whole before the damage is kept
    safe = sum(1 for _, t, _ in original if whole_chunks and t <= whole_chunks[-1].message_end_time)
    assert kept >= safe
    if kept:
        info = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        assert info["message_count"] == kept
        assert info["custom_data"]["bipgait.generator"] == "bipgait_ros.export.bag"
        with AnyReader([out]) as reader:  # the independent reader agrees
            assert sum(c.msgcount for c in reader.connections) == kept
    assert bipgait(venv_bin, ros_env, "bag", "check", str(out)).returncode == 0


def test_node_records_a_cut_bag_again_instead_of_serving_it(fault_node, fault_dirs, clients):
    from bipgait_ros.export.bag import check_bag

    cache, bags = fault_dirs
    name = "bipgait_cut_bag"
    proc = fault_node(name)
    first = clients.get_gait(f"/{name}/get_gait", 0.4)
    assert first.success and first.bag_path, first.message
    mcap = next(Path(first.bag_path).glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[:5000])  # cut short under the running node
    again = clients.get_gait(f"/{name}/get_gait", 0.4)
    assert again.success and again.bag_path == first.bag_path
    assert check_bag(again.bag_path) > 1000  # recorded again, whole
    assert "bag not served, will record it again" in proc.output()
    assert len(list(bags.glob(f"{Path(first.bag_path).name}.damaged-*"))) == 1  # kept aside
    proc.stop()
    # a bag damaged while no node ran is checked at the next start's first use
    mcap = next(Path(first.bag_path).glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[:-100])
    proc = fault_node(name)
    third = clients.get_gait(f"/{name}/get_gait", 0.4)
    assert third.success and check_bag(third.bag_path) > 1000
    assert "bag not served, will record it again" in proc.output()
