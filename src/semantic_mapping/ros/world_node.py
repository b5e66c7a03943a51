"""The world node: keeps the object map (:class:`~semantic_mapping.world.WorldModel`) on ROS.

Topics (private names; ``launch/world.launch`` remaps ``~observations`` to ``/objects``):

- in ``~observations`` (``semantic_mapping/ObjectArray``): one message per frame from the
  mapping node, in ``~frame_id``; processed on a worker thread in order, with up to
  ``~worker_queue`` frames waiting (one more drops the oldest waiting frame, counted as
  ``dropped``).
- out ``~objects`` (``ObjectArray``, no clouds) at ``~publish_rate``; ``~markers``
  (``visualization_msgs/MarkerArray``) and ``~map_cloud`` (``sensor_msgs/PointCloud2`` with
  ``rgb``, confirmed objects) at the same rate while someone subscribes.
- out ``~changes`` (``semantic_mapping/Changes``): with ``~change_detection``, for each frame
  whose view removed objects (seen through long enough, :mod:`semantic_mapping.world.change`)
  or confirmed new ones: the removed IDs and labels, likely moves, the added IDs; removals are
  logged and drawn in red on ``~markers`` (namespace ``removed``) for
  ``~change_removed_markers`` seconds.

Services: ``~remove_objects``, ``~query_objects``, ``~get_all_objects``, ``~clean_up``,
``~save_map``, ``~load_map`` (``semantic_mapping/srv``). A bad request (NaN or non-positive
radius, a non-finite centre, a path that resolves outside ``~map_dir`` unless
``~allow_paths_outside_map_dir``, an unwritable place, a broken map file) is answered with the
reason and leaves the map unchanged: Query, Save and Load answer ``success: false`` and a
message; Remove lists unknown IDs in ``not_found``. Bad observations (another frame, clouds
that do not convert, too few or too many points, NaN scores) are skipped with a throttled
error or warning and never reach the map.

A clean-up thread runs every ``~cleanup_period`` seconds (wall time; the rules compare
observation stamps), an autosave thread every ``~autosave_period``, and the map is saved to
``~map_dir`` on shutdown (unless the map there could not be loaded at start-up, so that a
damaged map is not overwritten).
"""

from __future__ import annotations

import os
import threading
import time
from typing import Callable, List, Optional, Set, Tuple

import rospy
from sensor_msgs.msg import PointCloud2
from visualization_msgs.msg import MarkerArray

from semantic_mapping.msg import Changes, ObjectArray
from semantic_mapping.ros import conversions, markers
from semantic_mapping.ros.diagnostics import StatsPublisher
from semantic_mapping.ros.worker import RECV_BUFFER, KeyedThrottle, LatestWorker
from semantic_mapping.srv import (CleanUp, CleanUpResponse, GetAllObjects, GetAllObjectsResponse,
                                  LoadMap, LoadMapResponse, QueryObjects, QueryObjectsResponse,
                                  RemoveObjects, RemoveObjectsResponse, SaveMap, SaveMapResponse)
from semantic_mapping.timing import StageStats
from semantic_mapping.world import (MapFormatError, MapPathError, UpdateResult, WorldConfig,
                                    WorldModel, read_map, resolve_map_path, save_map)
from semantic_mapping.world.persistence import map_exists


class _Periodic(threading.Thread):
    """Calls ``fn`` every ``period`` seconds (wall time) until :meth:`stop`; an error is
    logged (at most once per 10 s per kind) and the next call goes on."""

    def __init__(self, period: float, fn: Callable[[], None], name: str):
        super().__init__(name=name, daemon=True)
        self.period, self.fn = float(period), fn
        self._stop_event = threading.Event()
        self._throttle = KeyedThrottle(10.0)

    def run(self) -> None:
        while not self._stop_event.wait(self.period):
            try:
                self.fn()
            except Exception as exc:  # noqa: BLE001 - keep the thread alive, say why
                self._throttle.log(rospy.logerr, '%s: %s failed: %s'
                                   % (rospy.get_name(), self.name, exc))

    def stop(self) -> None:
        self._stop_event.set()


def update_from_msg(model: WorldModel, msg: ObjectArray,
                    stats: StageStats) -> Tuple[Optional[UpdateResult], List[str]]:
    """One ObjectArray (one frame) into ``model``, as the world node and the offline mapper do.

    Objects in another frame than the map's or that do not convert are skipped and counted
    (``wrong_frame``, ``bad_objects``); the others update the map in one batch at the message's
    stamp, with the message's ``view`` for change detection (a view that does not convert is
    left out: ``bad_views``). Timed into ``stats`` as ``update`` and ``update per object``;
    counts ``frames``, ``inserted``, ``merged``, ``replaced``, ``rejected``, ``views``,
    ``change_removed``, ``change_added``.

    Returns:
        The update's result (None when the whole message was refused) and the problems found,
        each a sentence that says what was wrong and what to do.
    """
    map_frame = model.cfg.frame_id
    frame = msg.header.frame_id
    if frame and frame != map_frame:
        stats.count('wrong_frame')
        return None, ['objects arrive in frame %r but the map is in %r; set the mapping node\'s '
                      'world frame or ~frame_id to the same frame' % (frame, map_frame)]
    records, problems = [], []
    for i, m in enumerate(msg.objects):
        if m.header.frame_id and m.header.frame_id != map_frame:
            stats.count('wrong_frame')
            problems.append('object %d (%r) is in frame %r, not %r; skipped'
                            % (i, m.label, m.header.frame_id, map_frame))
            continue
        try:
            records.append(conversions.msg_to_object(m))
        except (conversions.ConversionError, ValueError, TypeError, KeyError,
                OverflowError) as exc:   # a malformed cloud costs this object, not the frame
            stats.count('bad_objects')
            problems.append('object %d (%r) skipped: %s' % (i, m.label, exc))
    stamp = conversions.stamp_to_sec(msg.header.stamp)
    view = None
    try:
        view = conversions.msg_to_view(msg.view)
    except conversions.ConversionError as exc:
        stats.count('bad_views')
        problems.append('the frame\'s view is left out (no change detection evidence): %s' % exc)
    t0 = time.perf_counter()
    result = model.update(records, stamp if stamp > 0 else None, view=view)
    dt = time.perf_counter() - t0
    stats.add('update', dt)
    if records:
        stats.add('update per object', dt / len(records))
    stats.count('frames')
    stats.count('inserted', len(result.inserted))
    stats.count('merged', len(result.merged))
    stats.count('replaced', len(result.replaced))
    if result.rejected:
        stats.count('rejected', len(result.rejected))
    if result.change is not None:
        stats.count('views')
        stats.count('change_removed', len(result.change.removed))
        stats.count('change_added', len(result.change.added))
    return result, problems


class WorldNode:
    """Subscriptions, services, publishers and threads around one :class:`WorldModel`."""

    def __init__(self, cfg: WorldConfig):
        self.cfg = cfg
        self.name = rospy.get_name()
        self.model = WorldModel(cfg)
        self.stats = StageStats()
        self.map_dir = os.path.realpath(os.path.expanduser(cfg.map_dir)) if cfg.map_dir else ''
        self._save_lock = threading.Lock()
        self._map_dir_writable = True
        self._running = True
        self._published_ids: Set[int] = set()
        self.throttle = KeyedThrottle(5.0)
        self._autosave_throttle = KeyedThrottle(30.0)

        self.pub_objects = rospy.Publisher('~objects', ObjectArray, queue_size=1)
        self.pub_markers = rospy.Publisher('~markers', MarkerArray, queue_size=1)
        self.pub_cloud = rospy.Publisher('~map_cloud', PointCloud2, queue_size=1)
        self.pub_changes = rospy.Publisher('~changes', Changes, queue_size=10)
        self._load_at_start()

        self.worker = LatestWorker(self.process, self.stats, dropped='dropped',
                                   failed='failed_frames', log_error=rospy.logerr,
                                   throttle=self.throttle, prefix=self.name, name='world_update',
                                   describe=lambda msg: 'a frame of %d objects'
                                   % len(msg.objects), depth=cfg.worker_queue)
        self.services = [
            rospy.Service('~remove_objects', RemoveObjects, self._srv_remove),
            rospy.Service('~query_objects', QueryObjects, self._srv_query),
            rospy.Service('~get_all_objects', GetAllObjects, self._srv_get_all),
            rospy.Service('~clean_up', CleanUp, self._srv_clean_up),
            rospy.Service('~save_map', SaveMap, self._srv_save),
            rospy.Service('~load_map', LoadMap, self._srv_load),
        ]
        self.sub = rospy.Subscriber('~observations', ObjectArray, self._on_objects, queue_size=2,
                                    buff_size=RECV_BUFFER)
        self._threads: List[_Periodic] = []
        if cfg.cleanup_period > 0:
            self._threads.append(_Periodic(cfg.cleanup_period, self._clean_up, 'clean-up'))
        if cfg.autosave_period > 0 and self.map_dir:
            self._threads.append(_Periodic(cfg.autosave_period, self._autosave, 'autosave'))
        for t in self._threads:
            t.start()
        # reset=True: a bag that loops moves sim time backwards; the timer must survive it
        self._pub_timer = rospy.Timer(rospy.Duration(1.0 / cfg.publish_rate), self._publish,
                                      reset=True) if cfg.publish_rate > 0 else None
        self.diagnostics = StatsPublisher(self.stats, extra=self._extra_stats)
        rospy.on_shutdown(self.shutdown)
        rospy.loginfo('%s: %d objects in the map, listening on %s', self.name, len(self.model),
                      self.sub.resolved_name)

    # ------------------------------------------------------------------------------- input
    def _on_objects(self, msg: ObjectArray) -> None:
        self.worker.put(msg)

    def process(self, msg: ObjectArray) -> None:
        """Convert one ObjectArray and update the map with it (on the worker thread); each
        kind of problem is logged at most once per 5 s."""
        result, problems = update_from_msg(self.model, msg, self.stats)
        for text in problems:
            self.throttle.log(rospy.logerr, '%s: %s' % (self.name, text))
        if result is not None and result.rejected:
            self.throttle.log(rospy.logwarn, '%s: %d observation(s) not mapped: %s'
                              % (self.name, len(result.rejected),
                                 '; '.join(result.rejected[:3])))
        change = result.change if result is not None else None
        if change is not None and (change.removed or change.added):
            self._publish_change(change)

    def _publish_change(self, change) -> None:
        """``~changes`` for one frame's :class:`~semantic_mapping.world.change.Change`; removals
        logged and drawn on ``~markers``."""
        if change.removed:
            moved = dict(change.moved)
            rospy.loginfo('%s: change detection removed %s', self.name, ', '.join(
                '%s #%d%s' % (r.label, r.id, ' (moved? now #%d)' % moved[r.id]
                              if r.id in moved else '') for r in change.records))
        try:
            self.pub_changes.publish(conversions.change_to_msg(change, self.cfg.frame_id))
            if change.records and self.cfg.change_removed_markers > 0 \
                    and self.pub_markers.get_num_connections() > 0:
                header = conversions.make_header(rospy.Time.now(), self.cfg.frame_id)
                self.pub_markers.publish(MarkerArray(markers=markers.removed_markers(
                    change.records, header, self.cfg.change_removed_markers,
                    self.cfg.marker_text_size)))
        except rospy.ROSException:
            pass  # shutting down

    # ---------------------------------------------------------------------------- services
    def _srv_remove(self, req) -> RemoveObjectsResponse:
        removed, not_found = self.model.remove(req.ids)
        if removed:
            rospy.loginfo('%s: removed %d object(s) on request: %s%s', self.name, len(removed),
                          removed[:20], ' ...' if len(removed) > 20 else '')
        return RemoveObjectsResponse(removed=removed, not_found=not_found)

    def _srv_query(self, req) -> QueryObjectsResponse:
        c = req.center
        try:
            with self.stats.time('query'):
                found = self.model.query((c.x, c.y, c.z), req.radius, req.label,
                                         req.confirmed_only)
        except ValueError as exc:
            self.throttle.log(rospy.logwarn, '%s: refused query_objects: %s' % (self.name, exc))
            return QueryObjectsResponse(objects=[], success=False,
                                        message='%s; nothing was changed' % exc)
        return QueryObjectsResponse(objects=[conversions.object_to_msg(o, req.include_clouds)
                                             for o in found], success=True, message='')

    def _srv_get_all(self, req) -> GetAllObjectsResponse:
        with self.stats.time('get_all'):
            objs = self.model.get_all(req.confirmed_only)
        return GetAllObjectsResponse(objects=[conversions.object_to_msg(o, req.include_clouds)
                                              for o in objs])

    def _clean_up(self) -> List[int]:
        removed = self.model.clean_up()
        if removed:
            self.stats.count('cleaned', len(removed))
            rospy.logdebug('%s: clean-up removed %s', self.name, removed)
        return removed

    def _srv_clean_up(self, req) -> CleanUpResponse:
        return CleanUpResponse(removed=self._clean_up())

    def resolve_map_path(self, path: str) -> Tuple[Optional[str], str]:
        """(absolute path inside ``~map_dir``, '') or (None, why not); see
        :func:`semantic_mapping.world.resolve_map_path` (``~allow_paths_outside_map_dir``)."""
        try:
            return resolve_map_path(self.cfg.map_dir, path,
                                    self.cfg.allow_paths_outside_map_dir), ''
        except MapPathError as exc:
            return None, str(exc)

    def save(self, path: str = '') -> Tuple[bool, str]:
        """Save the map to ``path`` (resolved by :meth:`resolve_map_path`; '' = ``~map_dir``),
        atomically: a failed save leaves the previous map there intact.

        Returns:
            (True, ``'saved N objects to <path>'``) or (False, why not and what to do).
        """
        full, why = self.resolve_map_path(path)
        if full is None:
            return False, why
        with self._save_lock:
            objects = self.model.objects()
            try:
                os.makedirs(os.path.dirname(full), exist_ok=True)
                with self.stats.time('save'):
                    save_map(full, objects, frame_id=self.cfg.frame_id,
                             next_id=self.model.next_id)
            except OSError as exc:
                return False, ('could not save the map to %s: %s; check that the directory is '
                               'writable and has space (the previous map there is intact)'
                               % (full, exc))
        return True, 'saved %d objects to %s' % (len(objects), full)

    def _srv_save(self, req) -> SaveMapResponse:
        ok, message = self.save(req.path)
        (rospy.loginfo if ok else rospy.logwarn)('%s: save_map: %s', self.name, message)
        return SaveMapResponse(success=ok, message=message)

    def load(self, path: str = '', replace: bool = True) -> Tuple[bool, str]:
        """Load the map at ``path`` (resolved by :meth:`resolve_map_path`; '' = ``~map_dir``): all
        or nothing. ``replace``: True replaces the map (objects keep their IDs), False adds the
        objects (a taken ID gets a new one). A map saved in another frame than ``~frame_id`` is
        refused.

        Returns:
            (True, ``'loaded|added N objects from <path>'``) or (False, why not; the map is
            unchanged).
        """
        full, why = self.resolve_map_path(path)
        if full is None:
            return False, why
        try:
            saved = read_map(full)
        except MapFormatError as exc:
            return False, '%s; the current map is unchanged' % exc
        except OSError as exc:
            return False, ('cannot read the map at %s: %s; the current map is unchanged'
                           % (full, exc))
        if saved.frame_id != self.cfg.frame_id:
            return False, ('the map at %s is in frame %r, this node maps in %r; the current map '
                           'is unchanged' % (full, saved.frame_id, self.cfg.frame_id))
        try:
            ids = self.model.load(saved.objects, replace=replace, next_id=saved.next_id)
        except (TypeError, ValueError) as exc:   # load() checks everything before changing
            return False, ('the map at %s has an object the map cannot take (%s); the current '
                           'map is unchanged' % (full, exc))
        return True, '%s %d objects from %s' % ('loaded' if replace else 'added', len(ids), full)

    def _srv_load(self, req) -> LoadMapResponse:
        ok, message = self.load(req.path, req.replace)
        (rospy.loginfo if ok else rospy.logwarn)('%s: load_map: %s', self.name, message)
        return LoadMapResponse(success=ok, message=message, n_objects=len(self.model))

    def _load_at_start(self) -> None:
        """Load the map in ``~map_dir`` if there is one. If it cannot be loaded the node starts
        empty and neither autosave nor the save on shutdown overwrites that map."""
        if not self.map_dir:
            return
        # map_exists first finishes a save killed between its two renames (no map_dir then)
        if not map_exists(self.map_dir):
            rospy.loginfo('%s: no map in %s yet; starting empty', self.name, self.map_dir)
            return
        ok, message = self.load('', replace=True)
        if ok:
            rospy.loginfo('%s: %s', self.name, message)
        else:
            self._map_dir_writable = False
            rospy.logerr('%s: %s. Starting with an empty map; the map in ~map_dir will not be '
                         'overwritten automatically (save explicitly with ~save_map).'
                         % (self.name, message))

    def _autosave(self) -> None:
        """The autosave thread's call: save to ``~map_dir`` unless the map there could not be loaded
        at start-up; a failure is logged at most once per 30 s per kind."""
        if self._map_dir_writable:
            ok, message = self.save('')
            if not ok:
                self._autosave_throttle.log(rospy.logerr, '%s: autosave: %s'
                                            % (self.name, message))

    # --------------------------------------------------------------------------- publishing
    def _publish(self, event=None) -> None:
        """The publish timer: for each output with a subscriber, the objects without clouds, the
        markers (with DELETE markers for objects gone since the previous marker message) and the
        confirmed objects' class-coloured cloud, all stamped now in ``~frame_id``."""
        want_objects = self.pub_objects.get_num_connections() > 0
        want_markers = self.pub_markers.get_num_connections() > 0
        want_cloud = self.pub_cloud.get_num_connections() > 0
        if not (want_objects or want_markers or want_cloud):
            return
        objs = self.model.get_all()
        header = conversions.make_header(rospy.Time.now(), self.cfg.frame_id)
        try:
            if want_objects:
                self.pub_objects.publish(ObjectArray(
                    header=header, objects=[conversions.object_to_msg(o, False) for o in objs]))
            if want_markers:
                ids = {o.id for o in objs}
                self.pub_markers.publish(markers.marker_array(
                    objs, sorted(self._published_ids - ids), header, self.cfg.marker_text_size))
                self._published_ids = ids
            if want_cloud:
                points, rgb = markers.coloured_points(objs, confirmed_only=True)
                self.pub_cloud.publish(conversions.points_to_cloud(points, header, rgb))
        except rospy.ROSException:
            pass  # shutting down

    def _extra_stats(self):
        return {'objects': len(self.model), 'memory kB': self.model.memory_bytes() // 1024}

    # ----------------------------------------------------------------------------- shutdown
    def shutdown(self) -> None:
        """Once: stop the worker (a frame being merged finishes first), the clean-up and autosave
        threads, the publish timer and diagnostics; then, with ``~save_on_shutdown`` and a
        ``~map_dir``, save the map there unless the map there could not be loaded at start-up."""
        if not self._running:
            return
        self._running = False
        self.worker.stop()   # a frame being merged finishes before the map is saved
        for t in self._threads:
            t.stop()
        if self._pub_timer is not None:
            self._pub_timer.shutdown()
        self.diagnostics.shutdown()
        if self.cfg.save_on_shutdown and self.map_dir and self._map_dir_writable:
            ok, message = self.save('')
            (rospy.loginfo if ok else rospy.logerr)('%s: on shutdown: %s', self.name, message)
