"""A window of recent durations for median / p99 reporting. No ROS import."""

from __future__ import annotations

import math

import numpy as np


class LatencyWindow:
    """The last ``size`` durations [s], kept without allocating per sample."""

    def __init__(self, size: int = 5000):
        self._buf = np.zeros(size)
        # the same buffer, written through the buffer protocol: ``add`` runs once per 1 kHz
        # sample, where numpy's indexing code would run from cold caches (docs/performance.md)
        self._slots = memoryview(self._buf)
        self._size = size
        self._n = 0

    def add(self, value_s: float) -> None:
        self._slots[self._n % self._size] = value_s
        self._n += 1

    def summary(self) -> dict:
        """median_ms, p99_ms, max_ms of the window and the samples ever added; {} if none."""
        data = self._buf[:min(self._n, len(self._buf))]
        if not len(data):
            return {}
        # np.median + np.percentile's linear rule from one partial sort: it runs in the
        # 1 kHz thread (at the diagnostics rate), three times cheaper than the two calls
        n = len(data)
        ranks = [(n - 1) * q for q in (0.5, 0.99)]
        kth = sorted({int(math.floor(r)) for r in ranks} | {int(math.ceil(r)) for r in ranks} | {n - 1})
        part = np.partition(data, kth)

        def quantile(r):
            lo, hi = int(math.floor(r)), int(math.ceil(r))
            return part[lo] + (part[hi] - part[lo]) * (r - lo)
        return {'median_ms': float(quantile(ranks[0]) * 1e3),
                'p99_ms': float(quantile(ranks[1]) * 1e3),
                'max_ms': float(part[n - 1] * 1e3), 'samples': int(self._n)}
