"""The elbow packages' test tiers, as a pytest plugin (entry point ``pytest11``: every
package's ``colcon test`` loads it).

* default: unit tests and in-process node tests, deterministic: no assertion on a rate,
  a latency or a deadline (``make test-unit``);
* graph: tests of real node processes over DDS, asserting behaviour only, with generous
  bounded waits (``make test-graph``); marked ``@pytest.mark.graph``;
  ``make test``, the README's test command, runs both;
* timing: rates, latencies and detection times against thresholds, printing the figures:
  meaningful on a quiet machine only (``make test-timing``); marked ``@pytest.mark.timing``.

The tiers run are ``ELBOW_TEST_TIER`` (comma-separated, default ``default``) or
``--elbow-tier``; tests of the other tiers are deselected. Every test session gets its own ROS domain and localhost
discovery (``elbow_common.testing.isolate_dds``) before any test imports rclpy.
"""

from __future__ import annotations

import os

TIERS = ('default', 'graph', 'timing')


def _tiers(text: str) -> frozenset[str]:
    import argparse

    tiers = frozenset(t.strip() for t in text.split(',') if t.strip())
    unknown = sorted(tiers - set(TIERS))
    if unknown or not tiers:
        raise argparse.ArgumentTypeError(
            f'elbow test tiers {text!r}: expected a comma-separated subset of {", ".join(TIERS)}')
    return tiers


def pytest_addoption(parser):
    parser.addoption('--elbow-tier', type=_tiers, default=os.environ.get('ELBOW_TEST_TIER', 'default'),
                     help='which elbow test tiers to run, comma-separated '
                          '(default: $ELBOW_TEST_TIER or default)')


def pytest_configure(config):
    config.addinivalue_line('markers', 'graph: a test of real node processes over DDS (make test-graph)')
    config.addinivalue_line('markers', 'timing: a rate/latency/deadline threshold (make test-timing)')
    from elbow_common.testing import isolate_dds
    isolate_dds()


def tier_of(item) -> str:
    if item.get_closest_marker('timing'):
        return 'timing'
    if item.get_closest_marker('graph'):
        return 'graph'
    return 'default'


def pytest_collection_modifyitems(config, items):
    wanted = config.getoption('--elbow-tier')
    if isinstance(wanted, str):  # a default pytest does not pass through type=
        wanted = _tiers(wanted)
    keep, drop = [], []
    for item in items:
        (keep if tier_of(item) in wanted else drop).append(item)
    if drop:
        config.hook.pytest_deselected(items=drop)
        items[:] = keep
