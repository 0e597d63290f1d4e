"""Progress on a terminal only: `bipgait solve` shows iteration, cost, violation and
elapsed time on a pseudo-terminal (and nothing of it through pipes: test_solve.py); the
status line of atlas and multi-start counts what is done and what is still to do."""
from __future__ import annotations

import io
import os
import pty
import re
import subprocess
import sys

from bipgait_ros.gait.solve import Progress
from bipgait_ros.progress import TerminalProgress

SOLVE = [sys.executable, "-m", "bipgait_ros.cli", "solve", "--speed", "1.3", "--max-iter", "30"]


def run_on_pty(cmd, timeout=300) -> tuple[int, str]:
    """Run ``cmd`` with stdin, stdout and stderr on a pseudo-terminal; (exit code, output)."""
    master, slave = pty.openpty()
    proc = subprocess.Popen(cmd, stdin=slave, stdout=slave, stderr=slave, close_fds=True,
                            env=dict(os.environ, OMP_NUM_THREADS="1"))
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 4096)
        except OSError:      # EIO: the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    os.close(master)
    return proc.wait(timeout=timeout), b"".join(chunks).decode(errors="replace")


def test_solve_shows_progress_on_a_terminal(tmp_path):
    code, shown = run_on_pty(SOLVE + ["--out", str(tmp_path / "tty")])
    assert code == 5, shown           # 30 iterations: no optimum yet, a solver failure
    assert "IPOPT at 1.3 m/s" in shown
    # the status line is redrawn at most every REDRAW_S (0.1 s): some iterations, in order
    shown_iterations = [int(k) for k in re.findall(r"iteration +(\d+)  J ", shown)]
    assert shown_iterations and shown_iterations == sorted(shown_iterations), shown
    assert "violation" in shown and "elapsed" in shown and "\r\x1b[K" in shown
    # through pipes: test_solve.py's solves (test_solves_print_no_progress_through_pipes)


def test_status_line_counts_done_and_to_do():
    master, slave = pty.openpty()
    tty = os.fdopen(slave, "w")
    clock = iter(float(k) for k in range(100))
    progress = TerminalProgress(tty, clock=lambda: next(clock))
    assert progress.enabled
    progress.set_task("atlas", done=0, total=3, unit="speeds")
    progress.solver(Progress(7, 1234.5, 3.2e-4, 1.0), task="0.500 m/s")
    progress.finished_one("0.500 m/s: verified")
    progress.solver(Progress(2, 99.0, 1e-9, 1.0), task="0.600 m/s")
    progress.close()
    tty.close()           # then read to the end: a pty hands the writes over in pieces
    chunks = []
    while True:
        try:
            data = os.read(master, 65536)
        except OSError:   # EIO: the slave side is closed and everything was read
            break
        if not data:
            break
        chunks.append(data)
    os.close(master)
    shown = b"".join(chunks).decode()
    assert "[0/3 speeds done, 3 to do]  0.500 m/s  iteration    7  J 1234  violation 3.20e-04" in shown
    assert "0.500 m/s: verified\r\n" in shown           # a message line above the status
    assert "[1/3 speeds done, 2 to do]  0.600 m/s  iteration    2" in shown
    assert "elapsed" in shown


def test_quiet_without_a_terminal():
    out = io.StringIO()
    progress = TerminalProgress(out)
    assert not progress.enabled
    progress.set_task("atlas", done=0, total=2, unit="speeds")
    progress.solver(Progress(1, 2.0, 3.0, 4.0))
    progress.finished_one("0.500 m/s: verified")     # the log line stays, plainly
    progress.close()
    assert out.getvalue() == "0.500 m/s: verified\n"


def test_multistart_forwards_the_workers_iterations():
    """Each worker's solver iterations reach the caller's on_progress with its start's
    index (3 iterations each: no optimum, which is not the point here)."""
    from bipgait_ros.gait.multistart import guess_grid, multistart
    from bipgait_ros.service.settings import ServiceSettings, packaged_robot_file

    options = ServiceSettings().gait_options()
    options = type(options)(**{**options.as_dict(), "max_iter": 3})
    seen, rows_seen = [], []
    best, rows = multistart(packaged_robot_file(), options, 1.3, guess_grid()[:2], workers=1,
                            on_row=rows_seen.append, on_progress=lambda k, p: seen.append((k, p)))
    assert best is None and rows_seen == rows and len(rows) == 2
    for k in (0, 1):
        assert [p.iteration for i, p in seen if i == k][:3] == [1, 2, 3]
        assert all(isinstance(p, Progress) and p.elapsed_s >= 0 for i, p in seen if i == k)
