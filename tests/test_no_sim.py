"""Launch without the simulator (``elbow_graph(use_sim=False)``, = ``elbow launch --no-sim``):
the plant is started on its own as an external process, as a hardware driver would be,
and the loop must close exactly as it does with the simulator inside the graph.

Both ways: a constant reference (theta 0, phi 45 deg) from the rest pose (0, 0); the
controller must report RUNNING and the measured pose (plant -> fk_node) must come within
2 deg of the reference on both axes, within a bounded time. The plant is started last in
both cases (after the test's subscription to controller_state has matched), so the
test sees the loop start from rest.
"""

from __future__ import annotations

import math
import threading
import time

import pytest
from elbow_msgs.msg import ControllerState, Topics

from elbow_bringup.graph import elbow_graph
from elbow_tools.launcher import find_executable

TOL = math.radians(2.0)
CONVERGE_WITHIN_S = 10.0  # 45 deg at the gentle return's 20 deg/s takes ~2.3 s


def stamp_s(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


@pytest.mark.parametrize('use_sim', [False, True], ids=['external_plant', 'sim_in_graph'])
def test_loop_closes(launched, observer, use_sim):
    ros_node = observer.node
    # one process per node: the plant is started last, once our subscription is matched
    specs = elbow_graph(use_sim=use_sim, profile='constant', deployment='processes')
    assert ('plant_sim_node' in [s.name for s in specs]) == use_sim
    seen: dict = {}  # first RUNNING state, first state within TOL, latest
    lock = threading.Lock()

    def on_state(msg: ControllerState):
        with lock:
            seen['latest'] = msg
            if msg.mode != ControllerState.MODE_RUNNING:
                return
            seen.setdefault('first_running', msg)
            # against the profile's constant (0, 45 deg): controller_state's reference is the
            # one tracked, which starts at the measured pose (the gentle return) and joins it
            # joined by the tracked one once the return has caught up
            joined = abs(msg.reference_phi - math.radians(45.0)) < 1e-9 and abs(msg.reference_theta) < 1e-9
            if joined and abs(msg.measured_theta) < TOL and abs(msg.measured_phi - math.radians(45.0)) < TOL:
                seen.setdefault('converged', msg)

    sub = ros_node.create_subscription(ControllerState, Topics.CONTROLLER_STATE, on_state, 100)
    try:
        # the plant last (the simulator's spec, or the external process), once our state
        # subscription is matched: the loop can only start with it, so we see it start
        launched.start([s for s in specs if s.name != 'plant_sim_node'])
        deadline = time.monotonic() + 20.0
        while sub.get_publisher_count() < 1:
            assert time.monotonic() < deadline, 'controller_state never matched'
            time.sleep(0.02)
        if use_sim:
            launched.start([s for s in specs if s.name == 'plant_sim_node'])
        else:
            launched.start_process('external_plant',
                                   [find_executable('elbow_plant_sim', 'plant_sim_node')])
        # every edge of the loop connected (one publisher and one subscriber each)
        observer.wait_for_topics({'/' + t: (1, 1) for t in (
            Topics.PISTON_LENGTHS, Topics.MEASURED_ANGLES, Topics.REFERENCE_ANGLES,
            Topics.DUTY_CYCLES, Topics.CONTROLLER_STATE)}, timeout=30.0)
        deadline = time.monotonic() + CONVERGE_WITHIN_S + 20.0  # + start-up of the processes
        while 'converged' not in seen and time.monotonic() < deadline and not launched.early_exits:
            time.sleep(0.02)
        assert not launched.early_exits, {n: launched.logs(n)[-5:] for n in launched.early_exits}
        first, done, last = seen.get('first_running'), seen.get('converged'), seen.get('latest')
        assert first is not None, f'controller never RUNNING; last state {last}'
        # it started from the rest pose, far from the reference: the loop moved the arm there
        assert first.measured_phi < math.radians(10.0), first
        assert done is not None, (
            f'measured ({math.degrees(last.measured_theta):.1f}, {math.degrees(last.measured_phi):.1f})'
            f' deg vs reference ({math.degrees(last.reference_theta):.1f}, '
            f'{math.degrees(last.reference_phi):.1f}) deg')
        took = stamp_s(done) - stamp_s(first)
        assert took > 0.0
        assert done.reference_phi == pytest.approx(math.radians(45.0))
        print(f'\n{"simulator in graph" if use_sim else "external plant"}: from phi '
              f'{math.degrees(first.measured_phi):.1f} deg to within 2 deg of 45 deg in {took:.2f} s')
    finally:
        ros_node.destroy_subscription(sub)
