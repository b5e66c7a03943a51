"""The one newest-frames-win worker and the one keyed log throttle that every node uses.

Contract: nothing here blocks a ROS callback, and nothing here raises out of the worker
thread. The module imports no ROS; a node passes in rospy's log functions (``rospy.logwarn``,
``rospy.logerr``), so the lines still go to ``/rosout``, and tests pass a list's ``append``.

- :class:`LatestWorker`: a thread with a bounded queue (``depth`` items, the node's
  ``worker_queue`` parameter). :meth:`~LatestWorker.put` (from a subscriber callback) drops the
  oldest item still waiting when the queue is full and counts it in the node's
  :class:`~semantic_mapping.timing.StageStats` under the node's own counter name
  (``dropped_frames``, ``frames_dropped_busy``, ``dropped``), so a node never falls more than
  ``depth`` items (plus the one being handled) behind its input. An exception from the handler
  is counted, logged with its traceback (throttled) and survived: the next item is handled as
  usual.
- :class:`KeyedThrottle`: at most one line per kind of problem every ``period`` seconds, so
  one recurring problem does not hide another (``rospy.logwarn_throttle`` throttles per call
  site, whatever the text); the next line of a kind says how many were held back.

Usage::

    throttle = KeyedThrottle(5.0)
    worker = LatestWorker(self._handle, self.stats, dropped='frames_dropped_busy',
                          failed='frames_dropped_bad_input', log_error=rospy.logerr,
                          throttle=throttle, prefix=rospy.get_name(), name='mapping_worker')
    # subscriber callback:  worker.put(msg)
    # problems:             throttle.log(rospy.logwarn, '%s: %s' % (name, text), key='no_transform')
    # shutdown:             worker.stop()
"""

from __future__ import annotations

import collections
import os
import re
import threading
import time
import traceback
from typing import Any, Callable, Deque, Dict, Optional, Tuple

from semantic_mapping.timing import StageStats

_NUMBERS = re.compile(r'[0-9.]+')


def message_kind(text: str) -> str:
    """The kind of a log line: its text with every run of digits and dots replaced by ``#``
    (``'truncated: 100 bytes'`` and ``'truncated: 200 bytes'`` are one kind)."""
    return _NUMBERS.sub('#', text)


class KeyedThrottle:
    """At most one message per key every ``period`` seconds of ``clock``.

    Thread-safe. Keys are kinds of problem: a name the caller chooses (``'no_transform'``) or,
    in :meth:`log` without a key, the text with its numbers left out (:func:`message_kind`).

    Args:
        period: quiet time per key after a message, seconds (> 0).
        clock: monotonic seconds (``time.monotonic``; tests pass a fake).
    """

    def __init__(self, period: float = 5.0, clock: Callable[[], float] = time.monotonic):
        self.period = float(period)
        self.clock = clock
        # key -> (clock time of the last message let through, messages held back since)
        self._state: Dict[str, Tuple[float, int]] = {}
        self._lock = threading.Lock()

    def admit(self, key: str) -> Optional[int]:
        """None while ``key`` is in its quiet period (the message is counted as held back);
        otherwise the number of messages of ``key`` held back since the last one let through,
        and a new quiet period starts now."""
        now = self.clock()
        with self._lock:
            state = self._state.get(key)
            if state is not None and now - state[0] < self.period:
                self._state[key] = (state[0], state[1] + 1)
                return None
            self._state[key] = (now, 0)
            return state[1] if state is not None else 0

    def ready(self, key: str) -> bool:
        """True when a message of ``key`` may be logged now (and starts its quiet period)."""
        return self.admit(key) is not None

    def log(self, log: Callable[[str], None], text: str, key: Optional[str] = None) -> bool:
        """``log(text)`` unless a message of the same kind went out in the last ``period`` s.

        Args:
            log: where the line goes (``rospy.logerr``, ``rospy.logwarn``, ``list.append``).
            text: the whole line (the node name included).
            key: the kind of problem; default :func:`message_kind` of ``text``.

        Returns:
            Whether the line was logged. A line that follows held-back ones has
            ``' (N more like this in the last P s)'`` at the end of its first line.
        """
        hidden = self.admit(message_kind(text) if key is None else key)
        if hidden is None:
            return False
        if hidden:  # at the end of the first line (a traceback may follow)
            first, newline, rest = text.partition('\n')
            text = '%s (%d more like this in the last %g s)%s%s' % (first, hidden, self.period,
                                                                   newline, rest)
        log(text)
        return True


#: ``buff_size`` (bytes) of the subscriptions that carry images, DetectionArrays and
#: ObjectArrays. rospy's receive thread calls ``socket.recv(buff_size)``, which allocates a buffer
#: of that size on every call: 16 MiB cost 0.4-0.7 ms more CPU per large message than 256 KiB
#: (``bench/bench_messages.py``: the subscriber's CPU per rgb8 640x480 image or DetectionArray at
#: 30 Hz, the two buffers interleaved). The usual advice
#: of a buffer larger than the message keeps a slow callback from reading a backlog one message at
#: a time; here every callback only hands the message to a :class:`LatestWorker`, so the receive
#: thread never falls behind and a smaller buffer loses nothing.
RECV_BUFFER = 1 << 18


class LatestWorker:
    """A worker thread with a bounded queue where the newest items win.

    The thread starts in the constructor. Items are handled one at a time in the order they
    were put; at most ``depth`` wait, and putting one more drops the oldest waiting item. With
    ``depth`` 1 (a queue of one, every node's default) the worker always takes the newest item:
    a stage slower than its input skips what it cannot do. A larger ``depth`` lets a burst
    wait instead of being dropped, at up to ``depth`` items of added latency; it helps a stage
    with spare CPU, not one that shares too few cores with the rest of the graph.
    ``handle`` runs only on the worker thread.

    Args:
        handle: called with each item (e.g. a message, or a tuple of the messages of a frame).
        stats: the node's statistics; counters are added there.
        dropped: counter for an item replaced before it was handled (``dropped_frames``...).
        failed: counter for an item whose ``handle`` raised (``failed_frames``...).
        log_error: where the error line of a failure goes (``rospy.logerr``).
        throttle: throttles those lines per exception type and place (default: 5 s).
        prefix: starts every line (the node name).
        name: the thread's name.
        describe: item -> what it is, for the error line (default ``'a frame'``).
        depth: items that may wait, >= 1.

    Attributes:
        handled: items handed to ``handle`` so far (failures included), int.
    """

    def __init__(self, handle: Callable[[Any], None], stats: StageStats, dropped: str,
                 failed: str, log_error: Callable[[str], None],
                 throttle: Optional[KeyedThrottle] = None, prefix: str = '',
                 name: str = 'worker', describe: Optional[Callable[[Any], str]] = None,
                 depth: int = 1):
        if int(depth) < 1:
            raise ValueError('a worker queue holds at least 1 item, got depth %r' % (depth,))
        self.handle = handle
        self.depth = int(depth)
        self.stats = stats
        self.dropped = dropped
        self.failed = failed
        self.log_error = log_error
        self.throttle = throttle if throttle is not None else KeyedThrottle(5.0)
        self.prefix = prefix
        self.describe = describe
        self.handled = 0
        self._cv = threading.Condition()
        self._pending: Deque[Any] = collections.deque()
        self._stopped = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def put(self, item: Any) -> None:
        """Queue ``item``; when ``depth`` items wait already, the oldest of them is dropped (and
        counted in ``dropped``). Never blocks for longer than a lock. Ignored after
        :meth:`stop`."""
        with self._cv:
            if self._stopped:
                return
            if len(self._pending) >= self.depth:
                self._pending.popleft()
                self.stats.count(self.dropped)
            self._pending.append(item)
            self._cv.notify()

    @property
    def waiting(self) -> int:
        """Items queued and not yet taken by the thread."""
        with self._cv:
            return len(self._pending)

    def stop(self, timeout: Optional[float] = 5.0) -> bool:
        """Stop the thread: the items still waiting are not handled, the one being handled
        finishes. Waits up to ``timeout`` seconds (None: no limit) for the thread to end.

        Returns:
            True when the thread has ended (always True when called from ``handle`` itself,
            which cannot wait for its own thread).
        """
        with self._cv:
            self._stopped = True
            self._pending.clear()
            self._cv.notify_all()
        if threading.current_thread() is self._thread:
            return True
        self._thread.join(timeout)
        return not self._thread.is_alive()

    @property
    def alive(self) -> bool:
        """Whether the worker thread is running."""
        return self._thread.is_alive()

    def _run(self) -> None:
        """The thread: wait for an item, take it (freeing the slot for :meth:`put`) and hand it to
        ``handle``; an exception goes to :meth:`_failed` and the loop goes on. Returns on
        :meth:`stop`."""
        while True:
            with self._cv:
                while not self._pending and not self._stopped:
                    self._cv.wait()
                if self._stopped:
                    return
                item = self._pending.popleft()
            self.handled += 1
            try:
                self.handle(item)
            except Exception as exc:  # noqa: BLE001 - the node must survive a bad item
                self._failed(item, exc)

    def _failed(self, item: Any, exc: Exception) -> None:
        """Count ``failed`` and log one error line: the item (``describe``), the exception's type,
        text and innermost ``file:line``, and the traceback. Throttled per exception type and place,
        so that a different failure still shows."""
        self.stats.count(self.failed)
        where = traceback.extract_tb(exc.__traceback__)[-1]
        place = '%s:%d' % (os.path.basename(where.filename), where.lineno)
        try:
            what = self.describe(item) if self.describe is not None else 'a frame'
        except Exception:  # noqa: BLE001 - describing a broken item must not fail too
            what = 'a frame'
        text = '%s%s failed (%s: %s at %s); the node goes on\n%s' % (
            self.prefix + ': ' if self.prefix else '', what, type(exc).__name__, exc, place,
            ''.join(traceback.format_exception(type(exc), exc, exc.__traceback__)).rstrip())
        self.throttle.log(self.log_error, text, key='failed %s %s' % (type(exc).__name__, place))
