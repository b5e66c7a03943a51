"""A private ROS master and the processes around it, for the demo, the stress runs, the
benchmarks and the tests (nothing installed uses it).

:class:`RosSession` starts ``rosmaster --core`` on a free port with ``ROS_HOME`` and the logs in
a temporary directory, runs ``roslaunch`` / ``rosbag`` / ``rosservice`` against it, makes the
calling process a node of it (:meth:`RosSession.init_node`) and ends every process it started
(process groups: SIGINT, then SIGTERM, then SIGKILL) when it closes.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
import uuid
import xmlrpc.client
from typing import Callable, Dict, Hashable, List, Optional, Sequence


def wait_until_settled(poll: Callable[[], Hashable], timeout: float, quiet: float,
                       interval: float = 0.5) -> Optional[Hashable]:
    """Call ``poll`` every ``interval`` seconds until its value has not changed for ``quiet``
    seconds (or ``timeout`` has passed); returns the last value (None if never polled).

    E.g. "the map has stopped changing" after a bag ends: ``poll`` returns the number of objects
    and the sum of their detection counts from ``/world/get_all_objects``.
    """
    deadline = time.monotonic() + timeout
    last, since = None, time.monotonic()
    while time.monotonic() < deadline:
        state = poll()
        if state != last:
            last, since = state, time.monotonic()
        elif time.monotonic() - since >= quiet:
            break
        time.sleep(interval)
    return last


def free_port() -> int:
    """A TCP port on loopback that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(('127.0.0.1', 0))
        return int(s.getsockname()[1])


def end_process_group(p: subprocess.Popen, int_timeout: float = 10.0,
                      term_timeout: float = 3.0) -> Optional[int]:
    """End the process group led by ``p`` (started with ``start_new_session=True``): SIGINT
    (its handlers end what it started), then SIGTERM, then SIGKILL, waiting ``int_timeout`` /
    ``term_timeout`` / 3 s between them; then SIGKILL for anything left in the group (e.g. the
    nodes of a roslaunch that died). Returns ``p``'s exit status."""
    for sig, wait in ((signal.SIGINT, int_timeout), (signal.SIGTERM, term_timeout),
                      (signal.SIGKILL, 3.0)):
        if p.poll() is not None:
            break
        try:
            os.killpg(p.pid, sig)
        except ProcessLookupError:
            break
        try:
            p.wait(wait)
        except subprocess.TimeoutExpired:
            continue
    try:
        os.killpg(p.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    return p.returncode


class RosSession:
    """A ROS master on a free port and the processes started against it.

    Use as a context manager::

        with RosSession() as ros:
            ros.launch('semantic_mapping', 'semantic_mapping.launch', ['use_sim_time:=true'])
            ros.wait_for_nodes(['/world'], timeout=30)
            print(ros.run(['rosservice', 'list']))
    """

    def __init__(self, home: Optional[str] = None, keep_logs: bool = False):
        self._own_home = home is None
        self.home = home or tempfile.mkdtemp(prefix='semantic_mapping_ros_')
        self.keep_logs = keep_logs
        self.port = free_port()
        self.uri = 'http://127.0.0.1:%d/' % self.port
        self.env: Dict[str, str] = dict(os.environ)
        self.env.update({
            'ROS_MASTER_URI': self.uri,
            'ROS_HOME': self.home,
            'ROS_LOG_DIR': os.path.join(self.home, 'log'),
            'ROS_IP': '127.0.0.1',
            'PYTHONUNBUFFERED': '1',
        })
        self.env.pop('ROS_HOSTNAME', None)
        self._procs: List[subprocess.Popen] = []
        self._master: Optional[subprocess.Popen] = None

    @classmethod
    def attach(cls, home: str) -> 'RosSession':
        """A session for the master already in ``ROS_MASTER_URI`` (e.g. rostest's), with its
        ROS_HOME and logs in ``home``: :meth:`close` ends what it started, not the master (do
        not call :meth:`start`)."""
        ros = cls(home=home)
        ros.uri = os.environ['ROS_MASTER_URI']
        ros.env['ROS_MASTER_URI'] = ros.uri
        os.makedirs(ros.env['ROS_LOG_DIR'], exist_ok=True)
        return ros

    # ------------------------------------------------------------------------------ lifecycle
    def __enter__(self) -> 'RosSession':
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def start(self, timeout: float = 20.0) -> None:
        """Start ``rosmaster --core`` and wait until it answers."""
        os.makedirs(self.env['ROS_LOG_DIR'], exist_ok=True)
        self._master = self.popen(['rosmaster', '--core', '-p', str(self.port), '-w', '3'],
                                  log_name='rosmaster')
        deadline = time.monotonic() + timeout
        proxy = xmlrpc.client.ServerProxy(self.uri)
        while time.monotonic() < deadline:
            if self._master.poll() is not None:
                raise RuntimeError('rosmaster exited with code %s; see %s'
                                   % (self._master.returncode, self.log_path('rosmaster')))
            try:
                proxy.getSystemState('/semantic_mapping_session')
                break
            except OSError:
                time.sleep(0.1)
        else:
            raise RuntimeError('rosmaster did not answer on %s within %.0f s' % (self.uri, timeout))
        # roscore sets /run_id; ``roslaunch --wait`` polls for it without end until it exists.
        proxy.setParam('/semantic_mapping_session', '/run_id', str(uuid.uuid1()))
        # rosout collects the nodes' log messages, as roscore would start it.
        self.popen(['rosrun', 'rosout', 'rosout', '__name:=rosout'], log_name='rosout')

    def close(self) -> None:
        """End every process started here (latest first), then the master; remove ROS_HOME."""
        for p in reversed(self._procs):
            self.stop(p)
        self._procs = []
        if self._own_home and not self.keep_logs:
            shutil.rmtree(self.home, ignore_errors=True)

    def init_node(self, name: str) -> None:
        """Make this process a ROS node of this session's master:
        ``rospy.init_node(name, anonymous=True, disable_signals=True)`` with ``ROS_MASTER_URI``
        and ``ROS_IP`` set to the session's (rospy reads them once, from the environment; a
        process can be a node of one master only, once)."""
        os.environ['ROS_MASTER_URI'] = self.uri
        os.environ['ROS_IP'] = '127.0.0.1'
        import rospy
        rospy.init_node(name, anonymous=True, disable_signals=True)

    # ------------------------------------------------------------------------------ processes
    def log_path(self, name: str) -> str:
        """``<ROS_LOG_DIR>/<name>.out``: where :meth:`popen` writes a process's output."""
        return os.path.join(self.env['ROS_LOG_DIR'], '%s.out' % name)

    def popen(self, cmd: Sequence[str], log_name: Optional[str] = None,
              **kwargs) -> subprocess.Popen:
        """Start ``cmd`` in its own process group with the session's environment (or ``env``,
        e.g. the session's with ``DISPLAY`` added); output goes to
        ``<ROS_LOG_DIR>/<log_name>.out`` unless ``stdout`` is given."""
        if 'stdout' not in kwargs:
            name = log_name or os.path.basename(cmd[0])
            kwargs['stdout'] = open(self.log_path(name), 'ab')
            kwargs.setdefault('stderr', subprocess.STDOUT)
        kwargs.setdefault('stdin', subprocess.DEVNULL)
        env = kwargs.pop('env', self.env)
        p = subprocess.Popen(list(cmd), env=env, start_new_session=True, **kwargs)
        self._procs.append(p)
        return p

    def stop(self, p: subprocess.Popen, timeout: float = 10.0) -> Optional[int]:
        """End a process group: SIGINT, then SIGTERM, then SIGKILL."""
        end_process_group(p, timeout)
        if p.stdout is not None and not isinstance(p.stdout, int):
            try:
                p.stdout.close()
            except OSError:
                pass
        if p in self._procs:
            self._procs.remove(p)
        return p.returncode

    def launch(self, package: str, launch_file: str, args: Sequence[str] = (),
               log_name: str = 'roslaunch') -> subprocess.Popen:
        """``roslaunch package launch_file args...`` against this master."""
        return self.popen(['roslaunch', '--wait', package, launch_file] + list(args),
                          log_name=log_name)

    def run(self, cmd: Sequence[str], timeout: float = 60.0, check: bool = True) -> str:
        """Run a short command against this master and return its stdout (text)."""
        out = subprocess.run(list(cmd), env=self.env, stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, timeout=timeout, stdin=subprocess.DEVNULL)
        text = out.stdout.decode('utf-8', 'replace')
        if check and out.returncode != 0:
            raise RuntimeError('%s exited with %d:\n%s' % (' '.join(cmd), out.returncode, text))
        return text

    # ---------------------------------------------------------------------------------- graph
    def system_state(self):
        """(publishers, subscribers, services) as the master's getSystemState returns them."""
        code, msg, state = xmlrpc.client.ServerProxy(self.uri).getSystemState('/semantic_mapping')
        if code != 1:
            raise RuntimeError('getSystemState failed: %s' % msg)
        return state

    def nodes(self) -> List[str]:
        """Every node name the master knows (publishing, subscribing or serving), sorted."""
        names = set()
        for group in self.system_state():
            for _, members in group:
                names.update(members)
        return sorted(names)

    def services(self) -> List[str]:
        """Every advertised service name, sorted."""
        return sorted(name for name, _ in self.system_state()[2])

    def wait_for_nodes(self, names: Sequence[str], timeout: float = 30.0) -> List[str]:
        """Wait until every node in ``names`` is registered; returns the node list.

        Raises:
            TimeoutError: naming the nodes still missing.
        """
        return self._wait_for('nodes registered', names, self.nodes, timeout)

    def wait_for_services(self, names: Sequence[str], timeout: float = 30.0) -> List[str]:
        """Wait until every service in ``names`` is advertised; returns the service list."""
        return self._wait_for('services advertised', names, self.services, timeout)

    @staticmethod
    def _wait_for(what: str, names: Sequence[str], present_fn, timeout: float) -> List[str]:
        deadline = time.monotonic() + timeout
        while True:
            present = present_fn()
            missing = [n for n in names if n not in present]
            if not missing:
                return present
            if time.monotonic() > deadline:
                raise TimeoutError('%s after %.0f s: missing %s (present: %s)'
                                   % (what, timeout, ', '.join(missing), ', '.join(present)))
            time.sleep(0.2)
