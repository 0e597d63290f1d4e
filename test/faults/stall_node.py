"""``bipgait_node`` with one fault injected, for test_kills.py: ``os.fsync`` of a file
whose name matches ``$BIPGAIT_STALL_PATTERN`` (fnmatch) prints ``STALL <path>`` and
sleeps, so the test can SIGKILL the node in the middle of that write (the data is
written, not yet synced or renamed). Everything else is the installed node."""
from __future__ import annotations

import fnmatch
import os
import sys
import time

PATTERN = os.environ["BIPGAIT_STALL_PATTERN"]
_fsync = os.fsync


def _stalling_fsync(fd):
    try:
        name = os.readlink(f"/proc/self/fd/{fd}")
    except OSError:
        name = ""
    if fnmatch.fnmatch(os.path.basename(name), PATTERN):
        print(f"STALL {name}", flush=True)
        time.sleep(600)
    return _fsync(fd)


os.fsync = _stalling_fsync

from bipgait_ros.ros.node import main  # noqa: E402 - after the patch

sys.exit(main(sys.argv))
