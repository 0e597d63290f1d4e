"""The node process starts from the params file, refuses bad settings, stops cleanly."""
from __future__ import annotations

import signal
import time

import pytest


def _wait_for_log(proc, text: str, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while text not in proc.output():
        if proc.popen.poll() is not None:
            pytest.fail(f"node exited with {proc.popen.returncode}:\n{proc.output()}")
        if time.monotonic() > deadline:
            pytest.fail(f"no {text!r} in the node's output within {timeout} s:\n"
                        f"{proc.output()}")
        time.sleep(0.1)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_node_exits_cleanly_on_signal(node_factory, sig):
    proc = node_factory(name=f"bipgait_stop_{sig.name.lower()}")
    _wait_for_log(proc, "serving")
    t0 = time.monotonic()
    proc.popen.send_signal(sig)
    rc = proc.popen.wait(timeout=10)
    assert rc == 0, proc.output()
    assert time.monotonic() - t0 < 5.0
    assert "Traceback" not in proc.output(), proc.output()


def test_node_serves_under_its_own_name(node_factory):
    proc = node_factory(name="bipgait_other")
    _wait_for_log(proc, "serving /bipgait_other/get_gait")


def test_node_refuses_inconsistent_speed_range(node_factory):
    proc = node_factory(name="bipgait_bad",
                        extra_args=["-p", "min_speed:=1.5", "-p", "max_speed:=1.0"])
    rc = proc.popen.wait(timeout=30)
    assert rc == 2, proc.output()
    assert "min_speed" in proc.output() and "max_speed" in proc.output()


def test_node_refuses_missing_robot_file(node_factory, test_tmp_dir):
    missing = test_tmp_dir / "no_such_robot.yaml"
    proc = node_factory(name="bipgait_norobot",
                        extra_args=["-p", f"robot_file:={missing}"])
    rc = proc.popen.wait(timeout=30)
    assert rc == 2, proc.output()
    assert str(missing) in proc.output()
