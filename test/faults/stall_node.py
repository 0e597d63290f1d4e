"""``bipgait_node`` with one fault injected, for test_kills.py: ``os.fsync`` of a file
whose name matches ``$BIPGAIT_STALL_PATTERN`` (fnmatch) prints ``STALL <path>`` and
sleeps, so the test can SIGKILL the node in the middle of that write (the data is
written, not yet synced or renamed). Everything else is the installed node."""
from __future__ import annotations

import fnmatch
import os
import sys
import time



def _stalling_fsync(fd, _fsync=os.fsync):
    try:
        name = os.readlink(f"/proc/self/fd/{fd}")
    except OSError:
        name = ""
    if fnmatch.fnmatch(os.path.basename(name), os.environ["BIPGAIT_STALL_PATTERN"]):
        print(f"STALL {name}", flush=True)
        time.sleep(600)
    return _fsync(fd)


if __name__ == "__main__":  # (not in the solver processes, which import this module)
    os.fsync = _stalling_fsync
    from bipgait_ros.ros.node import main

    sys.exit(main(sys.argv))
