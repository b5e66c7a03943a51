#!/usr/bin/env python3
"""rostest: the package's launch file brings up nodes that run (each answers on its own XML-RPC
API from a live process and publishes its diagnostics), services that answer with their types,
topics published by the right nodes (the world node's seen publishing), and every node's
parameters as its config/*.yaml file says."""

import http.client
import os
import threading
import time
import unittest
import xmlrpc.client

import rosgraph
import rospkg
import rospy
import rosservice
import rostest
import yaml
from diagnostic_msgs.msg import DiagnosticArray

from semantic_mapping.msg import ObjectArray
from semantic_mapping.srv import GetAllObjects

CALLER = '/test_graph'


class _TimeoutTransport(xmlrpc.client.Transport):
    """XML-RPC over HTTP that gives up after ``timeout`` seconds (a stopped node never answers)."""

    def __init__(self, timeout: float):
        super().__init__()
        self.timeout = timeout

    def make_connection(self, host) -> http.client.HTTPConnection:
        conn = super().make_connection(host)
        conn.timeout = self.timeout
        return conn


class GraphTest(unittest.TestCase):
    def setUp(self):
        self.master = rosgraph.Master(CALLER)

    def _expected(self, name):
        """The non-empty list parameter ``~name`` (an empty one would make a check vacuous)."""
        value = rospy.get_param('~' + name)
        self.assertIsInstance(value, list, '~%s' % name)
        self.assertTrue(value, '~%s is empty: the test would check nothing' % name)
        return value

    def _wait(self, what, expected, present_fn, timeout=30.0):
        deadline = time.monotonic() + timeout
        present = []
        while time.monotonic() < deadline:
            present = present_fn()
            if all(e in present for e in expected):
                return present
            time.sleep(0.2)
        missing = [e for e in expected if e not in present]
        self.fail('%s missing after %.0f s: %s (present: %s)' % (what, timeout, missing, present))

    def _state(self):
        return self.master.getSystemState()

    def _nodes(self):
        names = set()
        for group in self._state():
            for _, members in group:
                names.update(members)
        return sorted(names)

    def test_nodes_run(self):
        expected = self._expected('expected_nodes')
        self._wait('nodes', expected, self._nodes)
        # the master's record outlives a dead node: ask each node's own API, then its process
        for name in expected:
            uri = self.master.lookupNode(name)
            api = xmlrpc.client.ServerProxy(uri, transport=_TimeoutTransport(10.0))
            try:
                code, status, pid = api.getPid(CALLER)
            except (OSError, xmlrpc.client.Error) as exc:
                self.fail('%s is registered at %s but does not answer: %s' % (name, uri, exc))
            self.assertEqual(code, 1, '%s getPid: %s' % (name, status))
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                self.fail('%s answered with pid %d, which is not running' % (name, pid))
            code, status, uri_again = api.getMasterUri(CALLER)
            self.assertEqual((code, uri_again), (1, rosgraph.get_master_uri()), status)
        # and each one's timers run: its diagnostics status arrives on /diagnostics
        seen = {}
        cv = threading.Condition()

        def on_diag(msg):
            with cv:
                for s in msg.status:
                    seen[s.name] = s.message
                cv.notify_all()
        sub = rospy.Subscriber('/diagnostics', DiagnosticArray, on_diag)
        try:
            deadline = time.monotonic() + 30.0
            with cv:
                while not set(expected) <= set(seen) and time.monotonic() < deadline:
                    cv.wait(0.5)
        finally:
            sub.unregister()
        self.assertEqual({n: seen.get(n) for n in expected}, {n: 'running' for n in expected},
                         'nodes without a diagnostics status after 30 s (seen: %s)' % seen)

    def test_services_answer(self):
        expected = self._expected('expected_services')   # [name, type] pairs
        names = [name for name, _ in expected]
        self._wait('services', names, lambda: sorted(s for s, _ in self._state()[2]))
        for name, srv_type in expected:
            # the service's own socket answers a probe with its type (rosservice type does this)
            uri = self.master.lookupService(name)
            try:
                header = rosservice.get_service_headers(name, uri)
            except rosservice.ROSServiceIOException as exc:
                self.fail('%s is registered at %s but does not answer: %s' % (name, uri, exc))
            self.assertEqual(header.get('type'), srv_type, name)
        # a read-only call is answered: a map with no objects yet
        get_all = '/world/get_all_objects'
        self.assertIn(get_all, names)
        res = rospy.ServiceProxy(get_all, GetAllObjects)(False, False)
        self.assertEqual(list(res.objects), [])

    def test_topics_published(self):
        expected = self._expected('expected_topics')   # [topic, type, publishing node]
        publishers = {}

        def present():
            publishers.clear()
            publishers.update((t, sorted(n)) for t, n in self._state()[0])
            return sorted(publishers)
        self._wait('topics', [t for t, _, _ in expected], present)
        types = dict(self.master.getTopicTypes())
        for topic, msg_type, node in expected:
            self.assertEqual(types.get(topic), msg_type, topic)
            self.assertIn(node, publishers[topic], topic)
        # the world node publishes its (empty) map at ~publish_rate while someone listens
        try:
            msg = rospy.wait_for_message('/world/objects', ObjectArray, timeout=15.0)
        except rospy.ROSException as exc:
            self.fail('/world/objects: nothing published: %s' % exc)
        self.assertEqual((msg.header.frame_id, list(msg.objects)), ('map', []))

    def test_parameters_are_the_config_files(self):
        self.maxDiff = None   # show which parameter differs
        config_dir = os.path.join(rospkg.RosPack().get_path('semantic_mapping'), 'config')
        # what the launch files set over the config files, with the launch arguments' defaults
        # (detection's model_path stays the file's '': the node finds its default model)
        launch_set = {
            '/mapping': {'world_frame': 'map'},
            '/world': {'frame_id': 'map'},
        }
        expected = self._expected('expected_config')   # [node, config file] pairs
        for node, filename in expected:
            with open(os.path.join(config_dir, filename)) as f:
                want = yaml.safe_load(f)
            self.assertTrue(want, filename)
            got = rospy.get_param(node)
            for key, value in launch_set.get(node, {}).items():
                self.assertIn(key, want, '%s sets %s, which %s lacks' % (node, key, filename))
                want[key] = value
            self.assertEqual(got, want, '%s parameters differ from %s' % (node, filename))


if __name__ == '__main__':
    rospy.init_node('test_graph', anonymous=True)
    rostest.rosrun('semantic_mapping', 'graph', GraphTest)
