"""Bare DDS ping-pong between two rclpy processes: the floor under the graph's latency.

    python -m elbow_tools.pingpong --ros-args -r __node:=pong -p role:=pong [-p executor:=...]
    python -m elbow_tools.pingpong --ros-args -r __node:=ping -p role:=ping -p rate_hz:=1000.0 \
        -p duration_s:=10.0 [-p executor:=... -p qos_reliability:=...]

The message is elbow_msgs/PistonLengths (the sensor sample, the same size on the wire),
on the same QoS (``elbow_common.qos.stream_qos``: depth 1, keep last, best_effort or
reliable), spun by the same executor and main loop as every elbow node
(``elbow_common.node_main.run``), so
the only thing missing compared with one hop of the graph is the node's own work.

``ping`` publishes at ``rate_hz`` on ``pingpong/ping`` with the send time in the header
stamp; ``pong`` echoes each sample, unchanged, on ``pingpong/pong``; ``ping`` takes the
round-trip time (RTT) when the echo arrives. After ``warmup_samples`` echoes it records
for ``duration_s`` and prints one line ``pingpong result: {json}`` (RTT median/p99/max
in ms, sent/received/lost); it then keeps answering until stopped (SIGINT).
One-way latency is taken as RTT / 2.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np
from elbow_msgs.msg import PistonLengths

from elbow_common.names import BASE_FRAME
from elbow_common.node_main import ElbowNode, run
from elbow_common.params import Param
from elbow_common.qos import qos_params, stream_qos

PING_TOPIC, PONG_TOPIC = 'pingpong/ping', 'pingpong/pong'
RESULT_PREFIX = 'pingpong result: '
RECORDING_LINE = 'pingpong recording'


def pingpong_params() -> list[Param]:
    return qos_params() + [
        Param('role', 'pong', 'ping (publishes, measures the round trip) or pong (echoes)',
              choices=('ping', 'pong'), read_only=True),
        Param('rate_hz', 1000.0, 'ping rate [Hz]', (1.0, 20000.0), read_only=True),
        Param('duration_s', 10.0, 'recording time after the warm-up [s]', (0.1, 3600.0),
              read_only=True),
        Param('warmup_samples', 500, 'echoes ignored before recording starts', (0, 1000000),
              read_only=True),
    ]


class PingPong(ElbowNode):
    node_name = 'pingpong'

    def __init__(self, *, standalone: bool = True, **node_options):
        super().__init__(self.node_name, pingpong_params(), standalone=standalone, **node_options)
        p = self.params
        qos = stream_qos(p['qos_reliability'])
        self.role = p['role']
        if self.role == 'pong':
            self._pub = self.create_publisher(PistonLengths, PONG_TOPIC, qos)
            self.create_subscription(PistonLengths, PING_TOPIC, self._pub.publish, qos)
            self.get_logger().info('pong ready')
            return
        self._pub = self.create_publisher(PistonLengths, PING_TOPIC, qos)
        self.create_subscription(PistonLengths, PONG_TOPIC, self._on_pong, qos)
        self._msg = PistonLengths()
        self._msg.header.frame_id = BASE_FRAME
        self._seq = 0
        self._warmup = p['warmup_samples']
        self._duration = p['duration_s']
        capacity = int(p['rate_hz'] * p['duration_s'] * 1.2) + 16
        self._rtt = np.zeros(capacity)
        self._n = 0
        self._echoes = 0
        self._record_from_seq: int | None = None
        self._record_until = None
        self._sent_at_start = 0
        self._done = False
        self._period = 1.0 / p['rate_hz']
        self.create_timer(self._period, self._ping)

    def _ping(self):
        if self._pub.get_subscription_count() == 0:  # not matched yet: nothing to measure
            return
        self._seq += 1
        now = time.time_ns()
        stamp = self._msg.header.stamp
        stamp.sec, stamp.nanosec = divmod(now, 1_000_000_000)
        self._msg.l1 = float(self._seq)
        self._pub.publish(self._msg)

    def _on_pong(self, msg: PistonLengths):
        now = time.time_ns()
        rtt = (now - (msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)) * 1e-9
        self._echoes += 1
        if self._done:
            return
        if self._record_from_seq is None:
            if self._echoes > self._warmup:
                self._record_from_seq = self._seq + 1
                self._record_until = time.monotonic() + self._duration
                print(RECORDING_LINE, flush=True)  # lets a caller sample CPU over the same window
            return
        if msg.l1 < self._record_from_seq:
            return
        if self._n < len(self._rtt):
            self._rtt[self._n] = rtt
            self._n += 1
        if time.monotonic() >= self._record_until:
            self._finish()

    def _finish(self):
        self._done = True
        sent = self._seq - self._record_from_seq + 1
        data = self._rtt[:self._n]
        result = {'sent': int(sent), 'received': int(self._n),
                  'lost_fraction': float(max(0, sent - self._n) / sent) if sent else 0.0,
                  'rtt_median_ms': float(np.median(data) * 1e3) if len(data) else None,
                  'rtt_p99_ms': float(np.percentile(data, 99) * 1e3) if len(data) else None,
                  'rtt_max_ms': float(data.max() * 1e3) if len(data) else None,
                  'duration_s': self._duration}
        print(RESULT_PREFIX + json.dumps(result), flush=True)


def main(argv=None):
    raise SystemExit(run(PingPong, sys.argv if argv is None else argv))


if __name__ == '__main__':
    main()
