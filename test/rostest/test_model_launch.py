#!/usr/bin/env python3
"""rostest: which model the detection node loads, and what a launch does when it cannot.

- ``semantic_mapping.launch model_path:=<missing file>`` (and a file that is not a model): the
  detection node logs one FATAL line naming the file and the fix, exits 2, and because it is
  ``required`` the whole launch (mapping and world nodes too) ends within ``~exit_timeout``.
- ``detection.launch`` with no model named, started from another working directory with
  ``SEMANTIC_MAPPING_SHARED`` unset (a shell that only sourced the workspace), loads the default
  model (the float32 export in the model cache that ``make setup`` made, checked by hash); with
  the shared directory pointing nowhere it still starts from the intact cached export.
"""

import os
import re
import shutil
import sys
import tempfile
import time
import unittest
import unittest.mock

import rospy
import rostest

from semantic_mapping.detection.models import (DEFAULT_NAME, cache_dir, default_model,
                                               read_manifest, sha256_file)
from semantic_mapping.paths import SHARED_ENV, SHARED_MODEL, shared_path

sys.path.insert(0, os.path.join(os.path.dirname(os.path.realpath(__file__)), '..'))
from support.session import RosSession  # noqa: E402


class ModelLaunchTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.timeout = float(rospy.get_param('~exit_timeout', 90.0))
        cls.tmp = tempfile.mkdtemp(prefix='model_launch_test_')
        default_model()     # what make setup does: the cached export exists and is checked

    @classmethod
    def tearDownClass(cls):
        shutil.rmtree(cls.tmp, ignore_errors=True)

    def session(self, name, env=None):
        ros = RosSession.attach(os.path.join(self.tmp, name))
        self.addCleanup(ros.close)
        for k, v in (env or {}).items():
            if v is None:
                ros.env.pop(k, None)
            else:
                ros.env[k] = v
        return ros

    def wait_exit(self, proc, log):
        deadline = time.monotonic() + self.timeout
        while proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        with open(log, errors='replace') as f:
            out = f.read()
        self.assertIsNotNone(proc.poll(), 'the launch still runs %.0f s after its detection node '
                             'could not start:\n%s' % (self.timeout, out[-3000:]))
        return out

    def test_a_launch_without_a_usable_model_ends(self):
        bad = os.path.join(self.tmp, 'not-a-model.onnx')
        with open(bad, 'wb') as f:
            f.write(b'not an onnx model' * 64)
        for i, (path, expect) in enumerate(((os.path.join(self.tmp, 'missing.onnx'),
                                             'model file not found: %s' % os.path.join(
                                                 self.tmp, 'missing.onnx')),
                                            (bad, 'cannot load %s with onnxruntime' % bad))):
            ros = self.session('bad%d' % i)
            proc = ros.launch('semantic_mapping', 'semantic_mapping.launch',
                              ['model_path:=' + path], log_name='launch')
            out = self.wait_exit(proc, ros.log_path('launch'))
            self.assertIn(expect, out)
            self.assertIn('tools/export_model', out)            # what to do
            self.assertIn('REQUIRED process [detection', out)
            self.assertIn('exit code 2', out)
            for node in ('/detection', '/mapping', '/world'):
                self.assertNotIn(node, ros.nodes(), '%s still registered' % node)

    def _starts_with_default_model(self, name, shared):
        ros = self.session(name, {'SEMANTIC_MAPPING_SHARED': shared})
        proc = ros.popen(['roslaunch', '--wait', 'semantic_mapping', 'detection.launch'],
                         log_name='launch', cwd=self.tmp)
        log = ros.log_path('launch')
        deadline = time.monotonic() + self.timeout
        out = ''
        while time.monotonic() < deadline and 'onnx backend:' not in out:
            self.assertIsNone(proc.poll(), 'the launch ended:\n%s' % out[-3000:])
            time.sleep(0.2)
            with open(log, errors='replace') as f:
                out = f.read()
        ros.wait_for_nodes(['/detection'], timeout=30)
        self.assertIn('onnx backend: default model %s' % os.path.join(cache_dir(), DEFAULT_NAME),
                      out)
        ros.stop(proc)
        return out

    def test_the_default_model_is_found_without_the_environment(self):
        path = os.path.join(cache_dir(), DEFAULT_NAME)
        out = self._starts_with_default_model('plain', None)
        logged = re.search(r'float32 export of (\S+) \(sha256 (\w+) of source (\w+)\)', out)
        self.assertIsNotNone(logged, out[-3000:])
        # with the variable unset the node's source is the shared model beside the repository,
        # checked by hash against the manifest (which may name another checkout's copy of the
        # same file: the cache is per user, not per checkout)
        with unittest.mock.patch.dict(os.environ):
            os.environ.pop(SHARED_ENV, None)
            beside = shared_path(*SHARED_MODEL)
        self.assertEqual(os.path.realpath(logged.group(1)), os.path.realpath(beside))
        manifest = read_manifest(path)
        self.assertEqual(logged.group(2), manifest['sha256'][:12])
        self.assertEqual(logged.group(3), sha256_file(beside)[:12])
        self.assertEqual(logged.group(3), manifest['source_sha256'][:12])

    def test_an_intact_cached_export_is_used_without_the_shared_model(self):
        out = self._starts_with_default_model('noshared', os.path.join(self.tmp, 'nowhere'))
        self.assertIn('is not there to check the cached export against', out)


if __name__ == '__main__':
    rospy.init_node('test_model_launch')
    rostest.rosrun('semantic_mapping', 'model', ModelLaunchTest)
