"""The nodes' one worker and one log throttle (semantic_mapping.ros.worker), without a master:
newest item wins and the replaced ones are counted, a failing item is counted, logged with its
traceback and survived, stop joins; the throttle is per key, per period, on an injected clock."""

import threading
import time

import pytest

from semantic_mapping.ros.worker import KeyedThrottle, LatestWorker, message_kind
from semantic_mapping.timing import StageStats

WAIT = 5.0  # s; every wait below ends as soon as the worker got there


def wait_for(cond, timeout=WAIT):
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            raise AssertionError('timed out waiting for the worker')
        time.sleep(0.005)


class Recorder:
    """A handler that records items; blocks on ``gate`` while ``block`` is set."""

    def __init__(self, fail_on=()):
        self.items = []
        self.started = threading.Event()
        self.gate = threading.Event()
        self.block = False
        self.fail_on = dict(fail_on)

    def __call__(self, item):
        self.started.set()
        if self.block:
            assert self.gate.wait(WAIT)
        self.items.append(item)
        if item in self.fail_on:
            raise self.fail_on[item]('bad item %r' % (item,))


def make_worker(handler, lines=None, **kw):
    stats = StageStats()
    lines = [] if lines is None else lines
    w = LatestWorker(handler, stats, dropped='frames_dropped_busy', failed='failed_frames',
                     log_error=lines.append, prefix='/node', name='test_worker', **kw)
    return w, stats, lines


def test_newest_item_wins_and_replaced_ones_are_counted():
    h = Recorder()
    h.block = True
    w, stats, _ = make_worker(h)
    try:
        w.put(1)
        assert h.started.wait(WAIT)          # 1 is being handled
        for i in (2, 3, 4):                  # 2 and 3 wait and are replaced
            w.put(i)
        assert stats.counters().get('frames_dropped_busy') == 2
        h.gate.set()
        wait_for(lambda: h.items == [1, 4])
        w.put(5)
        wait_for(lambda: len(h.items) == 3)
        assert h.items == [1, 4, 5]
        assert stats.counters().get('frames_dropped_busy') == 2   # 5 found the queue empty
        assert w.handled == 3
    finally:
        assert w.stop()


def test_a_deeper_queue_keeps_a_burst_in_order_and_drops_only_the_oldest_beyond_it():
    h = Recorder()
    h.block = True
    w, stats, _ = make_worker(h, depth=3)
    try:
        w.put(1)
        assert h.started.wait(WAIT)          # 1 is being handled
        for i in (2, 3, 4):                  # a burst the queue holds
            w.put(i)
        assert w.waiting == 3
        assert 'frames_dropped_busy' not in stats.counters()
        w.put(5)                             # one more: the oldest waiting (2) goes
        w.put(6)                             # and then 3
        assert stats.counters().get('frames_dropped_busy') == 2
        h.gate.set()
        wait_for(lambda: h.items == [1, 4, 5, 6])
        assert w.waiting == 0 and w.handled == 4
    finally:
        assert w.stop()


def test_a_queue_holds_at_least_one_item():
    with pytest.raises(ValueError, match='at least 1'):
        make_worker(Recorder(), depth=0)


def test_stop_drops_every_waiting_item():
    h = Recorder()
    h.block = True
    w, stats, _ = make_worker(h, depth=4)
    w.put(1)
    assert h.started.wait(WAIT)
    for i in (2, 3, 4):
        w.put(i)
    assert not w.stop(timeout=0)             # stopped, the queue emptied; 1 still runs
    assert w.waiting == 0
    h.gate.set()
    assert w.stop(WAIT)
    assert h.items == [1]


def test_nothing_is_counted_while_the_worker_keeps_up():
    h = Recorder()
    w, stats, _ = make_worker(h)
    try:
        for i in range(20):
            w.put(i)
            wait_for(lambda: len(h.items) == i + 1)
        assert h.items == list(range(20))
        assert 'frames_dropped_busy' not in stats.counters()
    finally:
        w.stop()


def test_a_failing_item_is_counted_logged_with_its_traceback_and_survived():
    h = Recorder(fail_on={'bad': ValueError})
    w, stats, lines = make_worker(h, describe=lambda item: 'frame %r' % item)
    try:
        w.put('bad')
        wait_for(lambda: len(lines) == 1)
        w.put('good')
        wait_for(lambda: h.items == ['bad', 'good'])
        assert stats.counters().get('failed_frames') == 1
        assert w.alive
        first, _, trace = lines[0].partition('\n')
        assert first.startswith("/node: frame 'bad' failed (ValueError: bad item 'bad' at "
                                'test_worker.py:')
        assert first.endswith('; the node goes on')
        assert trace.startswith('Traceback (most recent call last):')
        assert 'in __call__' in trace and trace.endswith("ValueError: bad item 'bad'")
    finally:
        w.stop()


def test_failures_are_throttled_per_exception_type_and_place():
    t = [100.0]
    h = Recorder(fail_on={'a': ValueError, 'b': KeyError})
    w, stats, lines = make_worker(h, throttle=KeyedThrottle(5.0, clock=lambda: t[0]))
    try:
        for n, item in enumerate(('a', 'a', 'a', 'b'), 1):  # 2 ValueErrors held back
            w.put(item)
            wait_for(lambda: stats.counters().get('failed_frames') == n)
        assert [line.split(' failed (')[1].split(':')[0] for line in lines] == \
            ['ValueError', 'KeyError']
        t[0] += 6.0
        w.put('a')
        wait_for(lambda: len(lines) == 3)
        assert '(2 more like this in the last 5 s)' in lines[2].partition('\n')[0]
    finally:
        w.stop()


def test_a_handler_error_while_describing_the_item_still_logs():
    def describe(item):
        raise RuntimeError('cannot describe')

    h = Recorder(fail_on={'x': OSError})
    w, stats, lines = make_worker(h, describe=describe)
    try:
        w.put('x')
        wait_for(lambda: len(lines) == 1)
        assert lines[0].startswith('/node: a frame failed (OSError: ')
    finally:
        w.stop()


def test_stop_joins_lets_the_current_item_finish_and_drops_the_waiting_one():
    h = Recorder()
    h.block = True
    w, stats, _ = make_worker(h)
    w.put(1)
    assert h.started.wait(WAIT)
    w.put(2)                                  # waiting when stop comes
    stopper = threading.Thread(target=lambda: result.append(w.stop(timeout=WAIT)))
    result = []
    stopper.start()
    time.sleep(0.05)
    assert stopper.is_alive()                 # stop waits for the item being handled
    h.gate.set()
    stopper.join(WAIT)
    assert result == [True] and not w.alive
    assert h.items == [1]                     # 2 was not handled
    w.put(3)                                  # after stop: ignored, not counted
    assert h.items == [1] and 'frames_dropped_busy' not in stats.counters()


def test_stop_of_an_idle_worker_and_from_the_handler_itself():
    w, _, _ = make_worker(Recorder())
    assert w.alive
    assert w.stop(timeout=WAIT) and not w.alive
    assert w.stop(timeout=WAIT)               # twice is fine

    out = []
    w2, _, _ = make_worker(lambda item: out.append(w2.stop(timeout=WAIT)))
    w2.put('stop')
    wait_for(lambda: out == [True])
    wait_for(lambda: not w2.alive)


def test_stop_timeout_reports_a_thread_still_running():
    h = Recorder()
    h.block = True
    w, _, _ = make_worker(h)
    w.put(1)
    assert h.started.wait(WAIT)
    assert w.stop(timeout=0.05) is False and w.alive
    h.gate.set()
    wait_for(lambda: not w.alive)


# ----------------------------------------------------------------------------------- throttle

def test_keyed_throttle_one_message_per_kind_per_period():
    t = [0.0]
    th = KeyedThrottle(5.0, clock=lambda: t[0])
    assert th.ready('no_transform') and th.ready('bad_input')
    assert not th.ready('no_transform')
    t[0] = 4.9
    assert not th.ready('bad_input')
    t[0] = 5.1
    assert th.ready('no_transform') and th.ready('bad_input')


def test_keyed_throttle_counts_what_it_held_back():
    t = [0.0]
    th = KeyedThrottle(2.0, clock=lambda: t[0])
    assert th.admit('k') == 0
    assert th.admit('k') is None and th.admit('k') is None
    assert th.admit('other') == 0
    t[0] = 2.0                                # the period is over at exactly 2 s
    assert th.admit('k') == 2
    assert th.admit('other') == 0


def test_throttled_log_is_per_kind_of_message():
    clock = [1000.0]
    th = KeyedThrottle(5.0, clock=lambda: clock[0])
    lines = []
    assert th.log(lines.append, '/det: frame skipped: ~color: image data is truncated: 100 bytes')
    assert not th.log(lines.append, '/det: frame skipped: ~color: image data is truncated: 200 '
                      'bytes')                                     # same kind: held back
    assert th.log(lines.append, '/det: frame skipped: ~color: image step 10 is smaller than '
                  'width 640')                                     # another kind
    clock[0] += 6.0
    assert th.log(lines.append, '/det: frame skipped: ~color: image data is truncated: 300 bytes')
    assert lines == ['/det: frame skipped: ~color: image data is truncated: 100 bytes',
                     '/det: frame skipped: ~color: image step 10 is smaller than width 640',
                     '/det: frame skipped: ~color: image data is truncated: 300 bytes '
                     '(1 more like this in the last 5 s)']


def test_throttled_log_with_a_key_and_a_multi_line_text():
    clock = [0.0]
    th = KeyedThrottle(5.0, clock=lambda: clock[0])
    lines = []
    th.log(lines.append, 'dropped: no transform at 1.5', key='no_transform')
    th.log(lines.append, 'dropped: something else entirely', key='no_transform')  # same key
    th.log(lines.append, 'dropped: no transform at 2.5', key='other')
    clock[0] = 10.0
    th.log(lines.append, 'first line\nTraceback\n  more', key='no_transform')
    assert lines == ['dropped: no transform at 1.5', 'dropped: no transform at 2.5',
                     'first line (1 more like this in the last 5 s)\nTraceback\n  more']


def test_message_kind_leaves_the_numbers_out():
    assert message_kind('stamp 12.5 s, 640x480') == message_kind('stamp 3.25 s, 1280x720')
    assert message_kind('truncated') != message_kind('step too small')


def test_throttle_is_thread_safe():
    th = KeyedThrottle(1000.0)
    let_through = []

    def hammer():
        for _ in range(500):
            if th.ready('k'):
                let_through.append(1)

    threads = [threading.Thread(target=hammer) for _ in range(4)]
    for x in threads:
        x.start()
    for x in threads:
        x.join()
    assert let_through == [1]
    assert th.admit('k') is None


@pytest.mark.parametrize('period', [0.5, 30.0])
def test_held_back_line_names_the_period(period):
    clock = [0.0]
    th = KeyedThrottle(period, clock=lambda: clock[0])
    lines = []
    th.log(lines.append, 'x')
    th.log(lines.append, 'x')
    clock[0] = period
    th.log(lines.append, 'x')
    assert lines[1] == 'x (1 more like this in the last %g s)' % period
