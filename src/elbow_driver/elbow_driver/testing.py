"""In-process tests of a DriverNode (the simulator's, or yours for the real arm) on
simulated time: the test is the clock and the controller, one message at a time.

    from elbow_common.testing import InProcess
    from elbow_driver.testing import DRIVER_TEST_ARGS, DriverProbe, stamp_of
    with InProcess(DRIVER_TEST_ARGS) as ros:
        node = ros.add(MyDriverNode(context=ros.context))
        probe = DriverProbe(ros, node)
        sample = probe.step()                  # /clock + 1 ms: one tick, one sample
        probe.send(0.2, -0.1, stamp_of(sample))   # answers that sample
        status = probe.report(lambda s: s.level == 0)

The node runs with ``use_sim_time``: its ticks, stamps and stamp checks follow the /clock
the probe publishes, so no assertion depends on how fast the machine is. Only the command
timeout and the cycle accounting stay on the OS monotonic clock (as in the field); their
timing is tested in the core, with FakeClock (elbow_driver/test/test_command_guard.py).
Topics are reliable here (``qos_reliability:=reliable``): a test waits for each message.
"""

from __future__ import annotations

import math

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from elbow_msgs.msg import DutyCycles, PistonLengths, Topics
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from elbow_common.qos import stream_qos
from elbow_common.status import level_of

#: the start-up arguments of a driver under test (append your own ``-p`` overrides)
DRIVER_TEST_ARGS = ['--ros-args', '-p', 'use_sim_time:=true', '-p', 'qos_reliability:=reliable',
                    '-p', 'diagnostics_period_s:=0.05']
START_NS = 1_000_000 * 1_000_000_000  # the simulated time the probe starts at
PERIOD_NS = 1_000_000


def stamp_of(msg) -> tuple[int, int]:
    return msg.header.stamp.sec, msg.header.stamp.nanosec


def values_of(status: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


class DriverProbe:
    """The controller's and the clock's side of one DriverNode (see the module docstring).

    ``samples`` and ``statuses`` collect what the node published (its own /diagnostics
    status only). ``handled()`` counts the commands the node has judged (accepted or
    refused), so ``send`` returns once its command was judged.
    """

    def __init__(self, ros, node, name: str = 'elbow_driver_probe'):
        self.ros = ros
        self.node = node
        self.now_ns = START_NS
        self.samples: list[PistonLengths] = []
        self.statuses: list[DiagnosticStatus] = []
        self.probe = ros.probe(name)
        qos = stream_qos('reliable')
        self.probe.create_subscription(PistonLengths, Topics.PISTON_LENGTHS, self.samples.append, qos)
        self.probe.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 100)
        self._clock = self.probe.create_publisher(Clock, '/clock', QoSProfile(depth=10))
        self.commander = self.probe.create_publisher(DutyCycles, Topics.DUTY_CYCLES, qos)
        self._wait_matched(self.commander)
        ros.spin_until(lambda: self._clock.get_subscription_count() >= 1, 'the node on /clock')
        ros.spin_until(lambda: self.probe.count_publishers(Topics.PISTON_LENGTHS) >= 1,
                       'piston_lengths discovered')
        self.set_clock(self.now_ns)

    def _on_diagnostics(self, msg):
        self.statuses += [s for s in msg.status if s.name == self.node.get_name()]

    def _wait_matched(self, publisher):
        self.ros.spin_until(lambda: publisher.get_subscription_count() >= 1,
                            'the node subscribed to duty_cycles')

    # ---------------------------------------------------------------- time
    def set_clock(self, ns: int) -> None:
        self.now_ns = ns
        self._clock.publish(Clock(clock=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)))

    def step(self, dt_ns: int = PERIOD_NS) -> PistonLengths:
        """Advance the simulated time by ``dt_ns``: the node ticks once; its sample."""
        before = len(self.samples)
        self.set_clock(self.now_ns + dt_ns)
        self.ros.spin_until(lambda: len(self.samples) > before, 'a piston_lengths sample')
        return self.samples[-1]

    def now(self) -> tuple[int, int]:
        """The simulated time now as (sec, nanosec)."""
        return divmod(self.now_ns, 1_000_000_000)

    # ---------------------------------------------------------------- commands
    def handled(self) -> int:
        guard = self.node.guard
        return guard.commands + sum(guard.rejected.values())

    def new_commander(self, name: str):
        """A second duty_cycles publisher on its own node (its own DDS GID)."""
        node = self.ros.probe(name)
        publisher = node.create_publisher(DutyCycles, Topics.DUTY_CYCLES, stream_qos('reliable'))
        self._wait_matched(publisher)
        return publisher

    def send(self, f1: float, f2: float, stamp: tuple[int, int] | None = None, publisher=None):
        """Publish one command (stamped now unless ``stamp``); returns once it was judged."""
        msg = DutyCycles(f1=float(f1), f2=float(f2))
        msg.header.stamp.sec, msg.header.stamp.nanosec = stamp or self.now()
        self.publish_and_wait(msg, publisher)

    def publish_and_wait(self, message, publisher=None):
        """Publish a DutyCycles message, or raw serialized bytes, and wait until judged."""
        before = self.handled()
        (publisher or self.commander).publish(message)
        self.ros.spin_until(lambda: self.handled() > before, 'the command judged')

    # ---------------------------------------------------------------- services, parameters
    def call(self, client, request):
        self.ros.spin_until(lambda: client.service_is_ready(), f'{client.srv_name} ready')
        future = client.call_async(request)
        self.ros.spin_until(future.done, f'{client.srv_name} answered')
        return future.result()

    def trigger(self, service: str):
        """Call the node's ``~/<service>`` (std_srvs/Trigger); its response."""
        name = f'{self.node.get_fully_qualified_name()}/{service}'
        return self.call(self.probe.create_client(Trigger, name), Trigger.Request())

    def set_parameters(self, **values):
        """Set the node's parameters through its set_parameters service (as ``ros2 param
        set`` does); the list of SetParametersResult."""
        name = f'{self.node.get_fully_qualified_name()}/set_parameters'
        request = SetParameters.Request(parameters=[
            Parameter(key, value=value).to_parameter_msg() for key, value in values.items()])
        return self.call(self.probe.create_client(SetParameters, name), request).results

    # ---------------------------------------------------------------- diagnostics
    def report(self, condition=lambda status: True, max_steps: int = 40) -> DiagnosticStatus:
        """The next status of the node that satisfies ``condition``, stepping the clock
        (by one diagnostics period at a time) until one comes."""
        seen = len(self.statuses)
        period_ns = int(round(self.node.params['diagnostics_period_s'] * 1e9))
        for _ in range(max_steps):
            for status in self.statuses[seen:]:
                if condition(status):
                    return status
            seen = len(self.statuses)
            self.step(period_ns)
            self.ros.spin_for(3)
        raise AssertionError(f'no status of {self.node.get_name()} satisfied the condition '
                             f'in {max_steps} diagnostics periods')


def level(status: DiagnosticStatus) -> int:
    return level_of(status.level)


def is_number(text: str) -> bool:
    try:
        return math.isfinite(float(text))
    except ValueError:
        return False
