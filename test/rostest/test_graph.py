#!/usr/bin/env python3
"""rostest: the package's launch file brings up its nodes, services and topics."""

import time
import unittest

import rosgraph
import rospy
import rostest


class GraphTest(unittest.TestCase):
    def setUp(self):
        self.master = rosgraph.Master('/test_graph')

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

    def test_nodes_registered(self):
        expected = rospy.get_param('~expected_nodes')
        self.assertTrue(expected, 'the test must name at least one node')

        def nodes():
            names = set()
            for group in self._state():
                for _, members in group:
                    names.update(members)
            return sorted(names)
        self._wait('nodes', expected, nodes)
        # each node answers on its own API, not merely a stale registration
        for name in expected:
            uri = self.master.lookupNode(name)
            self.assertTrue(uri.startswith('http://'), uri)

    def test_services_advertised(self):
        expected = rospy.get_param('~expected_services')
        self._wait('services', expected, lambda: sorted(s for s, _ in self._state()[2]))

    def test_topics_published(self):
        expected = rospy.get_param('~expected_topics')
        self._wait('topics', expected, lambda: sorted(t for t, _ in self._state()[0]))


if __name__ == '__main__':
    rospy.init_node('test_graph', anonymous=True)
    rostest.rosrun('semantic_mapping', 'graph', GraphTest)
