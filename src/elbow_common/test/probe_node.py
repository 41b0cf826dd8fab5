"""A minimal elbow node for elbow_common's process-level tests (run as a script)."""

import gc
import os
import sys
import time

from elbow_common.node_main import ElbowNode, run
from elbow_common.params import Param

PARAMS = [
    Param('gain', 1.5, 'a float', (0.0, 10.0)),
    Param('count', 3, 'an integer', (0, 10)),
    Param('mode', 'a', 'a choice', choices=('a', 'b')),
    Param('limit_s', 0.05, 'a safety limit', (0.001, 0.1), tighten_only=True),
    Param('rate_hz', 100.0, 'read-only', (1.0, 1000.0), read_only=True),
]


class ProbeNode(ElbowNode):
    node_name = 'fk_node'  # a graph name, so shared parameter files with fk_node sections apply

    def __init__(self, *, standalone: bool = True, **node_options):
        super().__init__(self.node_name, PARAMS, standalone=standalone, **node_options)
        self.get_logger().info(f'probe up: gain={self.params["gain"]!r} count={self.params["count"]!r}')
        self.ticks = 0
        self.create_timer(0.002, self.tick)

    def tick(self):
        self.ticks += 1
        if self.ticks == 3:  # what the main loop has done by now
            print(f'probe tick 3: rclpy timers {len(list(self.timers))}', flush=True)
            print(f'probe frozen objects {gc.get_freeze_count()}', flush=True)

    def close(self):
        print('probe closing', flush=True)
        time.sleep(float(os.environ.get('PROBE_CLOSE_HANG_S', '0')))  # a close() that sticks


if __name__ == '__main__':
    raise SystemExit(run(ProbeNode, sys.argv))
