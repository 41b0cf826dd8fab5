"""The elbow graph across two hosts. On the real arm the driver runs on the arm's board and
the control nodes may run on another computer. Here the two hosts are network namespaces
on this machine, made by the test and joined by a veth pair (a cable). The plant stands
for the driver in one; reference, fk and controller run in the other. Every process has the
session's ROS_DOMAIN_ID and the nodes' Fast DDS profile, with
ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET (elbow_integration_tests.two_hosts).

Shown, from inside each namespace (the test process hears neither):
1. the loop closes across the link and tracks the sine reference;
2. pulling the cable (its end taken down on either host) mid-motion closes the valves on
   the plant's own command timeout. The rods travel no further than the timeout allows,
   then hold, and the plant says why;
3. with the cable back, control resumes with a fresh PID and nothing integrated while the
   measurements were missing, and tracks again.

Behaviour only; how fast things happen is printed (pytest -s), not asserted. Skipped, with
the reason, where namespaces cannot be made (not root, no iproute2, no permission).
"""

import os

import pytest

from elbow_integration_tests import harness as fh
from elbow_integration_tests.netns import HostPair, HostsUnavailable
from elbow_integration_tests.two_hosts import scenario_link_cut, two_host_environment

# Tracking across the link: the median over RUNNING cycles of max(|theta* - theta|,
# |phi* - phi|) on the sine (30 deg amplitude, 0.2 Hz). Measured here in 26 runs of each cut
# side, 6 of them with two CPU hogs beside, on a machine shared with other work (load 5-22):
# 0.017-0.031 deg before the cut, 0.013-0.099 deg after the resume. The bound is 5 times the
# largest, so a loaded machine's watchdog holds do not trip it. A loop that does not close,
# or that tracks a stale pose, is off by degrees.
TRACKING_BOUND_DEG = 0.5


@pytest.fixture
def hosts():
    """Two namespaces (names with our pid), joined by a veth pair; removed afterwards,
    whatever happened."""
    try:
        pair = HostPair.create(f'e2h{os.getpid()}')
    except HostsUnavailable as exc:
        pytest.skip(f'cannot emulate two hosts here: {exc}')
    yield pair
    errors = pair.remove()
    assert not errors, errors


@pytest.fixture
def across(hosts):
    """A LaunchedGraph for processes on both hosts, stopped (every child ended) before the
    namespaces are removed."""
    from elbow_tools.launcher import LaunchedGraph
    graph = LaunchedGraph(echo=False, env=two_host_environment())
    yield graph
    graph.stop()


@pytest.mark.parametrize('cut_side', ['control', 'arm'])
def test_loop_across_two_hosts_holds_on_a_cut_link_and_resumes_fresh(hosts, across, tmp_path, cut_side):
    env = two_host_environment()
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SUBNET'
    assert env['ROS_DOMAIN_ID'] == os.environ['ROS_DOMAIN_ID']  # the session's own domain
    assert os.path.isfile(env['FASTDDS_DEFAULT_PROFILES_FILE'])  # the nodes' profile
    r = scenario_link_cut(across, hosts, tmp_path, cut_side)
    fh.report(r)

    # 1. the loop closes across the link and tracks
    assert r['running_before'] > 100, r  # 5 s of controller_state at 100 Hz, most RUNNING
    assert r['error_before_deg'] <= TRACKING_BOUND_DEG, r

    # 2. the cut: the plant, on its own, closes the valves within its command timeout
    assert r['late_crossings'] == 0, r  # the cut really cut: nothing crossed once it had taken
    assert r['plant_level'] == fh.ERROR and r['plant_message'].startswith('valves closed: no valid command'), r
    assert r['plant_valves'].startswith('closed (no valid command'), r
    # at the first sensor tick after the timeout (its own measure, rounded to the ms)
    assert r['plant_silence_s'] <= r['timeout_s'] + r['tick_s'] + 0.0005, r
    # the rods went no further than the fastest rod goes in the timeout and two ticks
    # (plus sensor noise), then held until the link was back
    assert r['travel_after_last_valid_m'] <= r['travel_bound_m'], r
    assert r['hold_deviation_m'] <= fh.STILL_TOL_M, r
    assert r['controller_message'].startswith('valves closed: no valid measurement'), r

    # 3. measurements missing: the controller held (never RUNNING) and integrated nothing
    assert r['states_during'] > 0 and fh.TIMEOUT in r['modes_during'], r
    assert fh.RUNNING not in r['modes_during'], r
    assert r['max_abs_i_during'] == 0.0 and r['max_abs_duty_during'] == 0.0, r
    assert r['first_stamp_after_restore_s'] >= 0.0, r  # no measurement crossed while it was down
    # its first cycle back is exactly a freshly reset PID's first update on that error
    assert r['first_running_d_term'] == [0.0, 0.0] and r['fresh_pid_mismatch'] < 1e-9, r
    # ... and it tracks again, the plant following its commands
    assert r['plant_follows_s'] > 0 and r['speed_after_m_s'] >= fh.MIN_SPEED_M_S, r
    assert r['running_fraction_after'] > 0.5, r
    assert r['error_after_deg'] <= TRACKING_BOUND_DEG, r
    assert not r['out_of_bounds'], r


def test_no_permission_for_namespaces_is_a_reason_to_skip():
    """Where namespaces cannot be made, HostPair.create says why (the two-host test skips
    with that reason): here root without CAP_SYS_ADMIN and CAP_NET_ADMIN, as in an
    unprivileged container."""
    import shutil
    import subprocess
    import sys
    setpriv = shutil.which('setpriv')
    if os.geteuid() != 0 or setpriv is None:
        pytest.skip('needs root and setpriv to take the capabilities away')
    script = ('import os\n'
              'from elbow_integration_tests.netns import HostPair, HostsUnavailable\n'
              'try:\n'
              '    HostPair.create(f"e2hcap{os.getpid()}").remove()\n'
              'except HostsUnavailable as exc:\n'
              '    print("unavailable:", exc)\n')
    caps = '-sys_admin,-net_admin'
    done = subprocess.run([setpriv, f'--inh-caps={caps}', f'--bounding-set={caps}', '--',
                           sys.executable, '-c', script], capture_output=True, text=True, timeout=60,
                          cwd=os.path.dirname(__file__))
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith('unavailable: ip netns add e2hcap'), done.stdout
    assert 'not permitted' in done.stdout, done.stdout
