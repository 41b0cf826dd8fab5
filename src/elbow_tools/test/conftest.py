"""Fixtures of elbow_tools' tests: a graph that is always stopped, a full disk and an
unwritable directory for the recording-failure tests. (Each test session's own ROS domain,
localhost discovery and DDS profile come with elbow_common's pytest plugin.)"""

import os
import shutil
import subprocess
import sys

import pytest


@pytest.fixture
def launched():
    """A LaunchedGraph (not echoing) that is always stopped after the test."""
    from elbow_tools.launcher import LaunchedGraph
    graph = LaunchedGraph(echo=False)
    yield graph
    graph.stop()


@pytest.fixture
def small_disk(tmp_path):
    """A 256 KiB tmpfs mounted on a fresh directory (needs root: skipped, with the reason,
    where it cannot be mounted); unmounted after the test."""
    where = tmp_path / 'small_disk'
    where.mkdir()
    if shutil.which('mount') is None:
        pytest.skip('no mount command here: cannot make a full disk')
    done = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=256k', 'tmpfs', str(where)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f'cannot mount a small tmpfs (needs root): {done.stderr.strip()}')
    try:
        yield where
    finally:
        subprocess.run(['umount', str(where)], capture_output=True)


@pytest.fixture
def unwritable_dir(tmp_path):
    """(a directory with mode 0o555, a command prefix under which it is unwritable): root
    ignores the mode, so as root the command runs without the capabilities that let it
    (setpriv); skipped where neither works."""
    where = tmp_path / 'read_only'
    where.mkdir()
    where.chmod(0o555)
    prefix = []
    if os.geteuid() == 0:
        setpriv = shutil.which('setpriv')
        if setpriv is None:
            where.chmod(0o755)
            pytest.skip('running as root without setpriv: a mode-0555 directory stays writable')
        prefix = [setpriv, '--inh-caps=-dac_override,-dac_read_search',
                  '--bounding-set=-dac_override,-dac_read_search', '--']
    probe = subprocess.run(prefix + [sys.executable, '-c', f'open({str(where / "probe")!r}, "w")'],
                           capture_output=True, text=True)
    if probe.returncode == 0:
        where.chmod(0o755)
        pytest.skip('the mode-0555 directory is writable here all the same')
    try:
        yield where, prefix
    finally:
        where.chmod(0o755)
