"""QoS of the elbow topics."""

from __future__ import annotations

from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from elbow_common.params import Param

#: controller_state, reference_angles, diagnostics and the display topics: reliable, depth 10
STATE_DEPTH = 10


def stream_qos(reliability: str) -> QoSProfile:
    """QoS of the 1 kHz sensor and command topics: keep last 1 (only the newest sample
    matters), best effort by default (a late sample is dropped, not queued)."""
    policy = ReliabilityPolicy.RELIABLE if reliability == 'reliable' else ReliabilityPolicy.BEST_EFFORT
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=policy)


def qos_params() -> list[Param]:
    return [Param('qos_reliability', 'best_effort', 'reliability of the high-rate sensor and '
                  'command topics (depth 1, keep last): best_effort drops a late sample instead '
                  'of queueing it', choices=('best_effort', 'reliable'), read_only=True)]
