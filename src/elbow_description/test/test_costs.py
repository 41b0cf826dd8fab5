"""What a joint state and a scene cost per call (timing tier: ``make test-timing`` on a quiet
machine; prints the figures). The thresholds are generous: the budget they guard is the
1 kHz loop's (fk_node builds a joint state in its cycle, at joint_state_rate_hz)."""

import time

import pytest

from elbow_description.scene import ElbowScene
from elbow_fk import kinematics
from elbow_fk.joint_state import JointStateBuilder

GEOMETRY = kinematics.Geometry.from_yaml()


def per_call_us(function, calls=20000, repeats=5) -> float:
    best = float('inf')
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(calls):
            function()
        best = min(best, (time.perf_counter() - start) / calls)
    return best * 1e6


@pytest.mark.timing
def test_a_joint_state_costs_a_few_microseconds():
    builder = JointStateBuilder(GEOMETRY)
    msg = builder.message()
    positions = per_call_us(lambda: builder.positions(0.3, 0.8))
    fill = per_call_us(lambda: builder.fill(msg, 1_700_000_000, 5, 0.3, 0.8))
    encode = per_call_us(lambda: builder.encode(1_700_000_000, 5, 0.3, 0.8))
    print(f'\njoint positions {positions:.1f} us, fill a JointState {fill:.1f} us, '
          f'encode its CDR bytes {encode:.1f} us')
    assert fill < 20.0 and encode < 20.0


@pytest.mark.timing
def test_a_scene_costs_well_under_a_marker_period():
    scene = ElbowScene(GEOMETRY)
    cost = per_call_us(lambda: scene.parts(0.3, 0.8, (0.5, -0.2)), calls=5000)
    print(f'\nscene of one pose {cost:.1f} us')
    assert cost < 200.0
