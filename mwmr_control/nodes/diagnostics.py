"""Diagnostics the way diagnostic_updater publishes them, plus what the safety layer decided.

One ``diagnostic_msgs/DiagnosticArray`` on the absolute ``/diagnostics``
topic at a fixed period (1 Hz by default), one status per task named
``"<node>: <task>"`` with the node's ``hardware_id``; each status carries
its latest values, how often each reason code was decided since start, and
the measured rate of each input topic over the last period. A change to a
worse level is published at once (diagnostic_updater's ``force_update``).
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Callable, TypeVar

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from mwmr_control.frames import split_stamp
from mwmr_control.nodes.runtime import steady_timer
from mwmr_control.nodes.wire import MalformedMessage
from mwmr_control.reasons import level_of

LEVELS = {"ok": DiagnosticStatus.OK, "warn": DiagnosticStatus.WARN, "error": DiagnosticStatus.ERROR}
_ORDER = {"ok": 0, "warn": 1, "error": 2}
DIAGNOSTICS_TOPIC = "/diagnostics"
T = TypeVar("T")


@dataclass
class _Task:
    level: str = "ok"
    message: str = "starting"
    values: dict[str, Any] = field(default_factory=dict)


class DiagnosticsReporter:
    """Collects a node's state and publishes it on ``/diagnostics`` at ``period_s``.

    Parameters
    ----------
    node : Node
    hardware_id : str
        ``DiagnosticStatus.hardware_id`` (the base this node drives).
    period_s : float
        Publishing period [s] (diagnostic_updater's default is 1 s).
    stamp_source : callable returning int, optional
        The header stamp [ns]; default the node's clock. Lockstep nodes pass
        their newest sample stamp (they run without ``/clock``).
    """

    def __init__(self, node: Node, hardware_id: str, period_s: float = 1.0,
                 stamp_source: Callable[[], int] | None = None) -> None:
        self.node = node
        self._stamp_source = stamp_source
        self.hardware_id = hardware_id
        self.prefix = node.get_name()
        self.reasons: Counter[str] = Counter()
        self._tasks: dict[str, _Task] = {}
        self._arrivals: Counter[str] = Counter()
        self._rates: dict[str, float] = {}
        self._window_start = time.monotonic()
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.publisher = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, qos)
        self.timer = steady_timer(node, period_s, self.publish)

    def count(self, reason: str) -> None:
        """One more decision with this reason code."""
        self.reasons[reason] += 1

    def arrived(self, topic: str) -> None:
        """One more message on an input topic (for the measured rates)."""
        self._arrivals[topic] += 1

    def decode(self, decoder: Callable[[bytes], T], data: bytes, reason: str, what: str) -> T | None:
        """``decoder(data)``, or None after counting ``reason`` and reporting why (bytes that do not decode).

        For the raw subscriptions (:mod:`mwmr_control.nodes.wire`): a malformed message is an input refused,
        like one the gate refuses.
        """
        try:
            return decoder(data)
        except MalformedMessage as exc:
            self.count(reason)
            self.set("inputs", reason, f"{what} rejected: {exc}")
            return None

    def set(self, task: str, reason: str, message: str, **values: Any) -> None:
        """The latest state of one task; its level follows the reason code. Worse news is published at once."""
        level = level_of(reason)
        state = self._tasks.setdefault(task, _Task())
        worse = _ORDER[level] > _ORDER[state.level]
        state.level, state.message = level, message
        state.values.update(values, reason=reason)
        if worse:
            self.publish(update_rates=False)

    def publish(self, update_rates: bool = True) -> None:
        """Publish every task now."""
        now = time.monotonic()
        if update_rates:
            span = max(now - self._window_start, 1e-9)
            self._rates = {topic: count / span for topic, count in self._arrivals.items()}
            self._arrivals.clear()
            self._window_start = now
        array = DiagnosticArray()
        if self._stamp_source is None:
            array.header.stamp = self.node.get_clock().now().to_msg()
        else:
            array.header.stamp.sec, array.header.stamp.nanosec = split_stamp(self._stamp_source())
        for task, state in self._tasks.items():
            status = DiagnosticStatus(level=LEVELS[state.level], name=f"{self.prefix}: {task}",
                                      message=state.message, hardware_id=self.hardware_id)
            values = dict(state.values)
            values.update({f"rate_hz {topic}": f"{rate:.2f}" for topic, rate in sorted(self._rates.items())})
            values.update({f"count {code}": n for code, n in sorted(self.reasons.items())})
            status.values = [KeyValue(key=str(k), value=_text(v)) for k, v in values.items()]
            array.status.append(status)
        self.publisher.publish(array)


def _text(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, (list, tuple)):
        return " ".join(_text(v) for v in value)
    return str(value)
