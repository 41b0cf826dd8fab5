"""DriverNode in-process, around a fake ArmInterface that records what reaches the valves,
on simulated time (elbow_driver.testing): one /clock step = one tick = one sample."""

from __future__ import annotations

import math

import pytest

from elbow_common.testing import InProcess
from elbow_driver.driver_node import DriverNode
from elbow_driver.testing import DRIVER_TEST_ARGS, DriverProbe, is_number, level, stamp_of, values_of

NAN = math.nan
CLOSED = (0.0, 0.0)
CONTRACT_KEYS = ('valves', 'rejected_total', 'latency_median_ms', 'latency_p99_ms', 'latency_max_ms',
                 'latency_samples', 'cycles', 'late_cycles', 'missed_cycles', 'command_sources',
                 'parameter_changes')


class RecordingArm:
    """An ArmInterface that records every write and returns ``reading``."""

    def __init__(self, params: dict):
        self.params = dict(params)
        self.writes: list[tuple[float, float]] = []
        self.reading = (0.012, 0.034)
        self.reads = 0
        self.closed = False

    def read(self, period_s: float) -> tuple[float, float]:
        self.reads += 1
        return self.reading

    def write(self, duty) -> None:
        self.writes.append(tuple(duty))

    def close(self) -> None:
        self.closed = True

    def status(self) -> dict:
        return {'board': 'recording', 'reads': self.reads}


@pytest.fixture
def rig():
    """(ros, node, probe): a DriverNode named fake_driver around a RecordingArm."""
    with InProcess(DRIVER_TEST_ARGS) as ros:
        node = ros.add(DriverNode('fake_driver', [], RecordingArm, context=ros.context))
        yield ros, node, DriverProbe(ros, node)


def open_valves(probe, duty=(0.2, -0.1)):
    sample = probe.step()
    probe.send(*duty, stamp=stamp_of(sample))
    assert probe.node.arm.writes[-1] == duty


def test_samples_carry_the_frame_the_readings_and_strictly_increasing_stamps(rig):
    _, node, probe = rig
    stamps = []
    for _ in range(20):
        sample = probe.step()
        assert stamp_of(sample) == probe.now()  # stamped at the sampling instant (its clock)
        assert sample.header.frame_id == 'elbow_base'
        assert (sample.l1, sample.l2) == node.arm.reading
        stamps.append(stamp_of(sample))
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    assert node.arm.reads == 20 and node.guard.cycles == 20


def test_duty_cycles_reach_write_only_when_the_guard_accepts_them(rig):
    _, node, probe = rig
    arm = node.arm
    assert arm.writes == [CLOSED]  # closed from the start
    probe.step()
    assert arm.writes == [CLOSED]  # no command yet: nothing opens
    open_valves(probe, (0.2, -0.1))
    refused = [((NAN, 0.3), None), ((0.3, 1.5), None), ((0.3, 0.3), (0, 0)),
               ((0.3, 0.3), 'too_old'), ((0.3, 0.3), 'future')]
    for duty, stamp in refused:
        sample = probe.step()
        if stamp == 'too_old':
            sec, nanosec = probe.now()
            stamp = (sec - 1, nanosec)
        elif stamp == 'future':
            sec, nanosec = probe.now()
            stamp = (sec + 1, nanosec)
        probe.send(*duty, stamp=stamp_of(sample) if stamp is None else stamp)
        assert arm.writes[-1] == CLOSED
    probe.publish_and_wait(b'\x00\x01\x00\x00not a DutyCycles message')
    assert dict(node.guard.rejected) == {'non_finite_duty': 1, 'duty_out_of_range': 1,
                                         'unstamped': 1, 'stamp_too_old': 1,
                                         'stamp_from_future': 1, 'malformed': 1}
    open_valves(probe, (-0.4, 0.4))
    assert set(arm.writes) <= {CLOSED, (0.2, -0.1), (-0.4, 0.4)}  # nothing refused was written
    assert arm.writes[1] == (0.2, -0.1) and arm.writes[2] == CLOSED  # closed at the first refusal


def test_emergency_stop_and_reset_services(rig):
    _, node, probe = rig
    assert probe.trigger('reset').success is False  # nothing latched
    open_valves(probe)
    response = probe.trigger('emergency_stop')
    assert response.success and response.message == 'valves closed, emergency stop latched'
    assert node.arm.writes[-1] == CLOSED
    writes = len(node.arm.writes)
    sample = probe.step()
    probe.send(0.5, 0.5, stamp=stamp_of(sample))  # valid, ignored while latched
    assert len(node.arm.writes) == writes
    status = probe.report(lambda s: 'emergency stop' in s.message)
    assert level(status) == 2 and values_of(status)['valves'].startswith('closed (emergency stop')
    response = probe.trigger('reset')
    assert response.success and response.message == 'emergency stop cleared'
    probe.step()
    assert len(node.arm.writes) == writes  # still closed after the reset ...
    open_valves(probe, (0.1, 0.1))  # ... until the next valid command


def test_diagnostics_carry_the_contract_keys(rig):
    _, node, probe = rig
    first = probe.report()
    assert level(first) == 1 and first.message == 'valves closed: waiting for the first valid command'
    assert first.hardware_id == 'elbow' and first.name == 'fake_driver'
    open_valves(probe)
    sample = probe.step()
    probe.send(NAN, 0.0, stamp=stamp_of(sample))
    status = probe.report(lambda s: int(values_of(s).get('latency_samples', 0)) >= 1
                          and int(values_of(s)['cycles']) >= 2)
    values = values_of(status)
    missing = [k for k in CONTRACT_KEYS if k not in values]
    assert not missing, values
    assert values['rejected_total'] == '1' and values['rejected_non_finite_duty'] == '1'
    assert values['command_sources'] == '1' and values['parameter_changes'] == '0'
    assert values['latency_samples'] == '1' and is_number(values['latency_median_ms'])
    assert all(v.isdigit() for k, v in values.items() if k.endswith('cycles'))
    assert values['board'] == 'recording' and values['reads'].isdigit()  # ArmInterface.status()
    assert values['valves'] == 'closed (rejected command (non finite duty))'


def test_a_second_commander_by_gid_latches_until_reset_with_one_left(rig):
    ros, node, probe = rig
    open_valves(probe)
    rogue = probe.new_commander('elbow_driver_probe')  # same node name, its own GID
    probe.send(0.3, 0.3, publisher=rogue)
    assert node.guard.rejected['second_source'] == 1 and node.arm.writes[-1] == CLOSED
    status = probe.report(lambda s: values_of(s)['command_sources'] == '2')
    assert level(status) == 2 and '2 sources publish duty_cycles' in status.message
    assert 'two nodes of the same name' in status.message
    assert probe.trigger('reset').success is False  # both still on the graph
    sample = probe.step()
    probe.send(0.3, 0.3, stamp=stamp_of(sample))
    assert node.arm.writes[-1] == CLOSED  # the genuine commander is refused too: latched
    ros.nodes[-1].destroy_publisher(rogue)
    assert probe.report(lambda s: values_of(s)['command_sources'] == '1')
    assert probe.trigger('reset').success
    open_valves(probe, (-0.2, 0.2))


def test_a_non_finite_reading_is_never_published_and_closes_the_valves(rig):
    ros, node, probe = rig
    open_valves(probe)
    samples = len(probe.samples)
    node.arm.reading = (NAN, 0.02)
    probe.set_clock(probe.now_ns + 1_000_000)
    ros.spin_until(lambda: node.guard.sensor_faults == 1, 'the faulty reading')
    ros.spin_for(5)
    assert len(probe.samples) == samples and node.arm.writes[-1] == CLOSED
    node.arm.reading = (0.011, 0.02)
    assert probe.step().l1 == 0.011
    assert all(math.isfinite(s.l1) and math.isfinite(s.l2) for s in probe.samples)


def test_close_writes_zero_then_closes_the_arm(rig):
    _, node, probe = rig
    open_valves(probe)
    node.close()
    assert node.arm.writes[-1] == CLOSED and node.arm.closed


def test_guard_limits_are_tighten_only_at_run_time(rig):
    _, node, probe = rig
    [result] = probe.set_parameters(command_timeout_s=0.08)
    assert not result.successful and 'safety limit' in result.reason
    [result] = probe.set_parameters(max_stamp_age_s=0.15)
    assert not result.successful and 'can only be lowered' in result.reason
    assert node.guard.command_timeout_s == 0.05
    [result] = probe.set_parameters(command_timeout_s=0.03)
    assert result.successful and node.guard.command_timeout_s == 0.03
    [result] = probe.set_parameters(max_stamp_age_s=0.02)
    assert result.successful
    status = probe.report(lambda s: values_of(s)['parameter_changes'] == '2')
    assert values_of(status)['last_parameter_change'].startswith('max_stamp_age_s: 0.1 -> 0.02')
    old = probe.step()  # the guard follows: a 30 ms old command is refused now
    probe.step(30_000_000)
    probe.send(0.1, 0.1, stamp=stamp_of(old))
    assert node.guard.rejected == {'stamp_too_old': 1}
    [result] = probe.set_parameters(sensor_rate_hz=500.0)
    assert not result.successful  # read-only
