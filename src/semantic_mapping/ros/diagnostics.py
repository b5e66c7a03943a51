"""Publish a node's :class:`~semantic_mapping.timing.StageStats` on ``/diagnostics``.

Each node publishes one ``diagnostic_msgs/DiagnosticStatus`` (name = node name) with the
median/p90 of every stage in milliseconds and every counter, at ``period`` seconds, and logs
the same summary every ``log_every`` seconds (0 = never). ``rostopic echo /diagnostics`` or
``rqt_runtime_monitor`` shows them.
"""

from __future__ import annotations

from typing import Callable, Dict, Optional

import rospy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from semantic_mapping.timing import StageStats


class StatsPublisher:
    """Publishes ``stats`` as one DiagnosticStatus on ``/diagnostics`` and logs a summary line.

    Args:
        stats: the node's timings and counters.
        period: seconds (ROS time, at least 0.05) between messages; <= 0 publishes none.
        log_every: seconds between ``loginfo`` lines of :meth:`StageStats.format`, sent with a
            message and only once there are samples; 0 = never.
        extra: called for each message; its items are added as more key/values (e.g. the world
            node's object count).
    """

    def __init__(self, stats: StageStats, period: float = 1.0, log_every: float = 10.0,
                 extra: Optional[Callable[[], Dict[str, object]]] = None):
        self.stats = stats
        self.extra = extra
        self._pub = rospy.Publisher('/diagnostics', DiagnosticArray, queue_size=5)
        self._name = rospy.get_name()
        self._log_every = float(log_every)
        self._last_log = rospy.Time(0)
        self._timer = rospy.Timer(rospy.Duration(max(period, 0.05)), self._tick, reset=True) if period > 0 \
            else None

    def status(self) -> DiagnosticStatus:
        """The status now: level OK, name and hardware_id the node name, and as string values per
        stage ``<stage> median ms`` and ``<stage> p90 ms`` (3 decimals) and ``<stage> samples``,
        then every counter, then the items of ``extra()``."""
        values = []
        for stage, s in self.stats.summary().items():
            values.append(KeyValue('%s median ms' % stage, '%.3f' % s['median_ms']))
            values.append(KeyValue('%s p90 ms' % stage, '%.3f' % s['p90_ms']))
            values.append(KeyValue('%s samples' % stage, str(s['n'])))
        for name, n in self.stats.counters().items():
            values.append(KeyValue(name, str(n)))
        if self.extra is not None:
            for k, v in self.extra().items():
                values.append(KeyValue(str(k), str(v)))
        return DiagnosticStatus(level=DiagnosticStatus.OK, name=self._name,
                                message='running', hardware_id=self._name, values=values)

    def _tick(self, event) -> None:
        if rospy.is_shutdown():
            return
        msg = DiagnosticArray()
        msg.header.stamp = rospy.Time.now()
        msg.status = [self.status()]
        try:
            self._pub.publish(msg)
        except rospy.ROSException:
            return
        now = rospy.Time.now()
        if self._log_every > 0 and (now - self._last_log).to_sec() >= self._log_every \
                and self.stats.summary():
            self._last_log = now
            rospy.loginfo('%s timing: %s', self._name, self.stats.format())

    def shutdown(self) -> None:
        """Stop the timer: no more messages or log lines."""
        if self._timer is not None:
            self._timer.shutdown()
