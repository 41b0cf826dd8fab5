"""Helpers of the elbow_tools tests: paths, and processes a test started."""

import os
import signal
import sys
import time
from pathlib import Path

FIXTURES = Path(__file__).resolve().parent / 'fixtures'
FAKE_NODE = FIXTURES / 'fake_node.py'
ELBOW = [sys.executable, '-m', 'elbow_tools.cli']


def pids_gone(pids, timeout: float = 10.0) -> list[int]:
    """The pids still alive (not zombies) after up to ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while True:
        left = [p for p in pids if alive(p)]
        if not left or time.monotonic() > deadline:
            return left
        time.sleep(0.02)


def alive(pid: int) -> bool:
    try:
        with open(f'/proc/{pid}/stat') as f:
            return f.read().rsplit(')', 1)[1].split()[0] not in ('Z', 'X')
    except OSError:
        return False


def kill_leftovers(pids):
    """SIGKILL pids a failed test left behind (only pids the test started)."""
    for pid in pids:
        if alive(pid):
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
