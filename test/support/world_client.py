"""The world node's services as navigation code calls them (rospy service proxies), for the
demo, the stress runs and the tests; one client for all of them.

Use in a process that is a ROS node (``rospy.init_node``, or
:meth:`support.session.RosSession.init_node`)::

    client = WorldClient()
    chairs = client.query((0.0, 0.0, 0.0), 2.0, 'chair', confirmed_only=True).objects
"""

from __future__ import annotations

from typing import Any, Dict, List, Sequence

from support.session import wait_until_settled


class WorldClient:
    """Service proxies to the world node (``<namespace>/get_all_objects``, ``query_objects``,
    ``remove_objects``, ``clean_up``, ``save_map``); the constructor waits for all of them.

    Answers are the services' response messages (``semantic_mapping/Object`` lists for
    :meth:`get_all`); positions in metres, world frame.
    """

    def __init__(self, timeout: float = 60.0, namespace: str = '/world'):
        import rospy
        from semantic_mapping import srv
        types = {'get_all_objects': srv.GetAllObjects, 'query_objects': srv.QueryObjects,
                 'remove_objects': srv.RemoveObjects, 'clean_up': srv.CleanUp,
                 'save_map': srv.SaveMap}
        for name in types:
            rospy.wait_for_service('%s/%s' % (namespace, name), timeout)
        proxies = {name: rospy.ServiceProxy('%s/%s' % (namespace, name), cls)
                   for name, cls in types.items()}
        self._get_all = proxies['get_all_objects']
        self._query = proxies['query_objects']
        self._remove = proxies['remove_objects']
        self._clean_up = proxies['clean_up']
        self._save = proxies['save_map']

    def get_all(self, confirmed_only: bool = False, include_clouds: bool = False) -> List[Any]:
        """Every object (``semantic_mapping/Object``), ordered by ID."""
        return self._get_all(confirmed_only=confirmed_only,
                             include_clouds=include_clouds).objects

    def query(self, center: Sequence[float], radius: float, label: str = '',
              confirmed_only: bool = False, include_clouds: bool = False):
        """The objects whose centroids lie within ``radius`` metres of ``center`` ((3,) metres),
        nearest first (``label`` '' = any). Returns the response (``objects``, ``success``,
        ``message``)."""
        from geometry_msgs.msg import Point
        return self._query(center=Point(*[float(v) for v in center]), radius=float(radius),
                           label=label, confirmed_only=confirmed_only,
                           include_clouds=include_clouds)

    def remove(self, ids: Sequence[int]):
        """Remove objects by ID; the response has ``removed`` and ``not_found``."""
        return self._remove(ids=[int(i) for i in ids])

    def clean_up(self) -> List[int]:
        """The world node's clean-up (unconfirmed objects past their time); the IDs removed."""
        return list(self._clean_up().removed)

    def save(self, path: str = ''):
        """Save the map (``path`` '' = the node's ``map_dir``); the response has ``success`` and
        ``message``."""
        return self._save(path=path)

    def snapshot(self) -> Dict[int, dict]:
        """id -> :func:`summary` of every object."""
        return {o.id: summary(o) for o in self.get_all()}

    def wait_settled(self, timeout: float = 40.0, quiet: float = 3.0) -> int:
        """Wait until the map (its object count and the sum of their detection counts) has not
        changed for ``quiet`` seconds, at most ``timeout`` seconds; returns the object count."""
        def state():
            objs = self.get_all()
            return len(objs), sum(o.n_detections for o in objs)
        last = wait_until_settled(state, timeout, quiet)
        return last[0] if last else 0

    def settled(self, timeout: float = 40.0, quiet: float = 3.0) -> Dict[int, dict]:
        """:meth:`snapshot` once the map has settled (:meth:`wait_settled`)."""
        self.wait_settled(timeout, quiet)
        return self.snapshot()


def summary(o: Any) -> dict:
    """The parts of an object the fault checks compare: ``id``, ``label``, ``n_detections``,
    ``confirmed``, ``first_seen`` (s) and ``centroid`` ((x, y, z) metres). ``o``: an
    ``Object`` message or a saved map's object (:func:`semantic_mapping.world.read_map`)."""
    first_seen = o.first_seen.to_sec() if hasattr(o.first_seen, 'to_sec') else o.first_seen
    c = o.centroid
    centroid = (c.x, c.y, c.z) if hasattr(c, 'x') else tuple(c)
    return {'id': int(o.id), 'label': o.label, 'n_detections': int(o.n_detections),
            'confirmed': bool(o.confirmed), 'first_seen': float(first_seen),
            'centroid': tuple(float(v) for v in centroid)}

