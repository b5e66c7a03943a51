#!/usr/bin/env python3
"""make demo: bring up the package on a private ROS master and show its interfaces.

Starts ``rosmaster`` on a free port (ROS_HOME and logs in a temporary directory), launches
``semantic_mapping.launch``, waits until every node the launch file declares is registered,
prints the nodes, services and topics, and shuts everything down.
"""

import argparse
import sys
import time

from semantic_mapping.ros.session import RosSession


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--timeout', type=float, default=60.0,
                        help='seconds to wait for the nodes (default 60)')
    parser.add_argument('--keep-logs', action='store_true', help='keep ROS_HOME and the logs')
    args = parser.parse_args(argv)

    with RosSession(keep_logs=args.keep_logs) as ros:
        print('ROS master on %s, ROS_HOME=%s' % (ros.uri, ros.home))
        declared = [n.strip() for n in ros.run(['roslaunch', '--nodes', 'semantic_mapping',
                                                 'semantic_mapping.launch']).split()]
        print('launch file declares: %s' % (', '.join(declared) or '(no nodes)'))
        launch = ros.launch('semantic_mapping', 'semantic_mapping.launch')
        t0 = time.monotonic()
        try:
            ros.wait_for_nodes(declared + ['/rosout'], timeout=args.timeout)
        except TimeoutError as exc:
            print('FAILED: %s\n--- roslaunch output:\n%s' % (exc, open(ros.log_path('roslaunch')).read()))
            return 1
        print('all nodes up after %.1f s' % (time.monotonic() - t0))
        for title, cmd in (('nodes', ['rosnode', 'list']), ('services', ['rosservice', 'list']),
                           ('topics', ['rostopic', 'list'])):
            print('\n== %s\n%s' % (title, ros.run(cmd).strip()))
        for title, cmd in (('semantic_mapping/ObjectArray', ['rosmsg', 'show', 'semantic_mapping/ObjectArray']),
                           ('semantic_mapping/QueryObjects', ['rossrv', 'show', 'semantic_mapping/QueryObjects'])):
            print('\n== %s\n%s' % (title, ros.run(cmd).strip()))
        if launch.poll() is not None:
            print('FAILED: roslaunch exited with %s' % launch.returncode)
            return 1
    print('\ndemo finished: every process ended')
    return 0


if __name__ == '__main__':
    sys.exit(main())
