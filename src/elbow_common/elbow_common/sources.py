"""One source per stream, judged by publisher identity. No ROS import.

Every consumer of a 1 kHz stream (fk_node: piston_lengths, controller_node: elbow_angles and
reference_angles, the driver: duty_cycles) expects exactly one publisher. Two of them
(a second driver, a stray bag replay, a second graph on the same domain, a rogue node) must
never be mixed: the arm would follow whichever sample came last. ``SourceGuard`` is that
rule for one stream:

* A source is the DDS publisher's GID (the writer's endpoint identifier, carried with every
  sample). A node name is only a label for messages: any node can take any name.
* The first source heard becomes the expected one. A sample from another source while the
  expected one is live (heard within ``live_window_s``, whatever the graph lists at that
  instant) is a conflict:
  from then on every sample is refused (the consumer fails safe: valves closed) until the
  conflict is resolved.
* A sample from another source while the expected one is on the graph but silent is
  refused without a latch: a restarted node (a new GID) waits until its dead predecessor's
  endpoints have left the graph (the nodes' DDS lease: 2 s). Should the silent one speak
  again meanwhile, both are heard: a conflict.
* Once the expected source has left the graph, the next source takes over with a fresh
  stamp history (a restarted driver or controller).
* A conflict is resolved when only one publisher is left on the graph and
  - for a command or reference stream: a deliberate ``reset()`` (the node's ~/reset), which
    is refused while the conflict is still present;
  - for a sensor stream (``auto_clear_s`` set): by itself once no second source has been
    heard for ``auto_clear_s``; the remaining publisher becomes the expected source.
* If the expected source has left the graph (a restarted driver or controller gets a new
  GID), the next source takes over with a fresh stamp history.
* Stamps are checked per source (``StampGuard``): a rogue's stamps can never make the
  genuine samples look out of order.
* Where the middleware does not name the publisher of a sample (rclpy 7.1.6, Jazzy: no
  ``publisher_gid`` in the message info), the source is ``UNKNOWN`` and the rule falls back
  on the writer's sequence numbers, which only grow: a sample whose number is not above the
  last one came from another writer. While the last one is live, that is a conflict (at most
  one foreign sample is used first: one numbered above the genuine's); after it fell silent,
  a restart. Named on the graph; a sensor conflict releases once one publisher has been left
  alone on the graph for ``auto_clear_s``.

The graph is read through an injected ``publishers()`` callable (GID and node name of each
publisher on the topic), only off the normal path: a sample from an unexpected source, a
``refresh``, a reset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

from elbow_common.stamps import StampGuard


@dataclass(frozen=True)
class Publisher:
    gid: bytes
    node: str  # fully qualified node name, for messages only


UNKNOWN = b''  # a sample whose publisher the middleware does not name


@dataclass
class Conflict:
    heard: dict[bytes, float]  # every source heard since it began -> monotonic time last heard
    since: float  # monotonic time it was detected
    alone_since: float | None = None  # one publisher left on the graph since (monotonic)

    @property
    def sources(self) -> tuple[bytes, ...]:
        return tuple(self.heard)


def short_gid(gid: bytes) -> str:
    """A GID as people read it in a diagnostic (the last 6 bytes: entity and a bit of
    the participant, enough to tell two publishers apart)."""
    return gid[-6:].hex()


class SourceGuard:
    """The single-source rule for one stream (see the module docstring)."""

    #: a source heard within this long [s] is live: at 1 kHz, 50 samples; at 100 Hz, 5
    LIVE_WINDOW_S = 0.05

    def __init__(self, stream: str, stamps: StampGuard,
                 publishers: Callable[[], Sequence[Publisher]], *, auto_clear_s: float | None = None,
                 live_window_s: float = LIVE_WINDOW_S):
        self.stream = stream
        self._limits = stamps
        self._publishers = publishers
        self.auto_clear_s = auto_clear_s
        self.live_window_s = float(live_window_s)
        self.expected: bytes | None = None
        self._expected_heard = -math.inf
        self._sequence: int | None = None  # UNKNOWN sources: the last sequence number heard
        self._stamps = self._fresh_stamps()
        self.conflict: Conflict | None = None
        self._names: dict[bytes, str] = {}

    def _fresh_stamps(self) -> StampGuard:
        return StampGuard(self._limits.max_age_s, self._limits.max_lead_s)

    def set_stamp_limits(self, max_age_s: float, max_lead_s: float) -> None:
        self._limits.max_age_s = self._stamps.max_age_s = float(max_age_s)
        self._limits.max_lead_s = self._stamps.max_lead_s = float(max_lead_s)

    # ---------------------------------------------------------------- per sample
    def admit(self, source: bytes, sec: int, nanosec: int, now_stamp: float,
              now_mono: float, advance: bool = True, sequence: int | None = None) -> str | None:
        """None if the sample may be used, else the reason it is refused:
        second_source (this sample started a conflict), source_conflict (a conflict is
        latched), previous_source_present (a newcomer waiting for its silent predecessor to
        leave the graph), or a stamp reason of the source's own history. ``advance=False``
        checks the stamp without making it the newest (see ``StampGuard.check``).
        ``sequence``: the writer's sequence number of the sample (used for UNKNOWN sources)."""
        if self.conflict is not None:
            self.conflict.heard[source] = now_mono
            return 'source_conflict'
        if source == UNKNOWN:
            return self._admit_unnamed(sec, nanosec, now_stamp, now_mono, advance, sequence)
        if source != self.expected:
            if self.expected is not None:
                on_graph = self.expected in self._read_graph()  # (and the names, for messages)
                # live: a conflict whatever the graph says this instant (a graph read can
                # lag or miss an endpoint; the samples do not)
                if now_mono - self._expected_heard <= self.live_window_s:
                    self.conflict = Conflict({self.expected: self._expected_heard, source: now_mono},
                                             now_mono)
                    return 'second_source'
                if on_graph:
                    return 'previous_source_present'
            self._take_over(source)
        self._expected_heard = now_mono
        return self._stamps.check(sec, nanosec, now_stamp, advance)

    def _admit_unnamed(self, sec, nanosec, now_stamp, now_mono, advance, sequence) -> str | None:
        if self.expected != UNKNOWN:
            self._take_over(UNKNOWN)
        if sequence is not None and self._sequence is not None and sequence <= self._sequence:
            # a writer's sequence numbers only grow: another writer sent this one
            if now_mono - self._expected_heard <= self.live_window_s:
                self.conflict = Conflict({UNKNOWN: now_mono}, now_mono)
                self._read_graph()  # the names, for the diagnostic
                return 'second_source'
            self._stamps = self._fresh_stamps()  # the silent one was restarted: a new writer
        self._sequence = sequence
        self._expected_heard = now_mono
        return self._stamps.check(sec, nanosec, now_stamp, advance)

    def _take_over(self, source: bytes) -> None:
        self.expected = source
        self._expected_heard = -math.inf
        self._sequence = None
        self._stamps = self._fresh_stamps()

    def _read_graph(self) -> set[bytes]:
        """The GIDs on the graph now (and their node names, for messages)."""
        publishers = self._publishers()
        self._names.update({p.gid: p.node for p in publishers})
        return {p.gid for p in publishers}

    # ---------------------------------------------------------------- graph events
    def refresh(self, now_mono: float) -> None:
        """Re-read the graph (call it at a low rate, e.g. with diagnostics): clears a sensor
        stream's conflict once it has been gone long enough, forgets an expected source
        that left the graph."""
        gids = self._read_graph()
        conflict = self.conflict
        if conflict is None:
            if self.expected not in (None, UNKNOWN) and self.expected not in gids:
                self.expected = None  # it left: the next source takes over, stamps fresh
            return
        if len(gids) > 1:
            conflict.alone_since = None
            return
        if conflict.alone_since is None:
            conflict.alone_since = now_mono
        if self.auto_clear_s is None:
            return
        if UNKNOWN in conflict.heard:  # no names per sample: the graph alone says it is over
            done = now_mono - conflict.alone_since >= self.auto_clear_s
        else:
            done = all(now_mono - t >= self.auto_clear_s
                       for g, t in conflict.heard.items() if g not in gids)
        if done:
            self._resolve(gids)

    def reset(self) -> str | None:
        """A deliberate reset of a latched conflict. None if cleared (or none latched),
        else why it stays latched."""
        if self.conflict is None:
            return None
        publishers = self._publishers()
        self._names.update({p.gid: p.node for p in publishers})
        if len(publishers) > 1:
            return f'{len(publishers)} publishers on {self.stream} still: ' + self.names(
                [p.gid for p in publishers])
        self._resolve({p.gid for p in publishers})
        return None

    def _resolve(self, gids: set[bytes]) -> None:
        unnamed = UNKNOWN in self.conflict.heard
        self.conflict = None
        if unnamed:
            self._take_over(UNKNOWN)
        elif len(gids) == 1:
            self._take_over(next(iter(gids)))
        else:
            self.expected = None
            self._stamps = self._fresh_stamps()

    # ---------------------------------------------------------------- words
    def name(self, gid: bytes) -> str:
        return f'{self._names.get(gid, "unknown node")} (gid {short_gid(gid)})'

    def names(self, gids) -> str:
        return ' and '.join(self.name(g) for g in gids)

    def describe_conflict(self) -> str:
        """One line naming the sources of the latched conflict ('' if none)."""
        if self.conflict is None:
            return ''
        sources = self.conflict.sources
        if UNKNOWN in sources:  # named by the graph: the middleware does not say who sent what
            sources = tuple(g for g in self._names if g != UNKNOWN) or sources
            sources = tuple(g for g in sources if g in self._read_graph()) or sources
        nodes = [self._names.get(g) for g in sources]
        second_graph = len(set(nodes)) < len(nodes) and None not in nodes
        text = f'{len(sources)} sources publish {self.stream}: {self.names(sources)}'
        if second_graph:
            text += ' (two nodes of the same name: a second graph on this ROS domain?)'
        return text
