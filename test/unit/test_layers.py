"""The package's layers hold.

1. Every core module (every module of ``src/semantic_mapping`` outside the ``ros/`` subpackage)
   imports in a fresh interpreter where ROS is absent: a meta path finder makes every import of
   ``rospy``, ``rosbag``, ``genpy``, ``tf2_ros``, ... and the message packages raise
   ImportError, whether ROS is installed or not.
2. No core module names a ROS module or ``semantic_mapping.ros`` in any import statement,
   including imports inside functions (which the import test cannot reach).
3. The package has no import cycle. The graph is built statically with :mod:`ast` from every
   import statement of every module of ``src/semantic_mapping`` (``ros/`` included): absolute
   and relative imports, imports inside functions and under ``if TYPE_CHECKING:`` all count.
   A deferred import only moves a cycle's failure from import time to call time (or, for a type
   checker, to check time) and hides that two modules depend on each other, which is what this
   test is about. ``from pkg import name`` is an edge to ``pkg.name`` when that is a module,
   else to ``pkg`` (its ``__init__``); importing ``a.b.c`` is an edge to ``a.b.c`` only (the
   parent packages Python runs first are not counted: a package's ``__init__`` that re-exports
   its submodules would otherwise be in a cycle with each of them).

The last tests check the checkers themselves on small packages written to ``tmp_path`` with a
planted cycle and a planted ROS import.
"""

import ast
import json
import os
import subprocess
import sys
import textwrap
from typing import Dict, List, Sequence, Tuple

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.realpath(__file__))))
SRC = os.path.join(ROOT, 'src')
PACKAGE = 'semantic_mapping'

#: top-level ROS packages and the package's own generated messages; blocked and never imported
#: by the core
BLOCKED = ('rospy', 'rosbag', 'genpy', 'genmsg', 'tf2_ros', 'tf2_py', 'tf', 'rosgraph',
           'message_filters', 'roslib', 'rospkg', 'roslaunch', 'rostest', 'rosunit', 'rosnode',
           'rosservice', 'rostopic', 'rosmsg', 'cv_bridge', 'actionlib',
           'std_msgs', 'std_srvs', 'sensor_msgs', 'geometry_msgs', 'visualization_msgs',
           'diagnostic_msgs', 'tf2_msgs', 'rosgraph_msgs', 'nav_msgs',
           PACKAGE + '.msg', PACKAGE + '.srv')
#: the ROS layer of the package: the core does not import it
ROS_LAYER = PACKAGE + '.ros'


def is_under(name: str, prefixes: Sequence[str]) -> bool:
    """Whether the dotted module ``name`` is one of ``prefixes`` or inside one of them."""
    return any(name == p or name.startswith(p + '.') for p in prefixes)


def module_files(src: str, package: str) -> Dict[str, str]:
    """Dotted module name -> file of every module of ``src/package`` (``__init__.py`` gives the
    package's own name), sorted by name."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(os.path.join(src, package)):
        dirnames[:] = sorted(d for d in dirnames if d != '__pycache__')
        rel = os.path.relpath(dirpath, src).split(os.sep)
        for f in filenames:
            if not f.endswith('.py'):
                continue
            parts = rel if f == '__init__.py' else rel + [f[:-3]]
            out['.'.join(parts)] = os.path.join(dirpath, f)
    return dict(sorted(out.items()))


def core_modules(modules: Sequence[str], ros_layer: str = ROS_LAYER) -> List[str]:
    """The modules outside the ROS layer."""
    return [m for m in modules if not is_under(m, [ros_layer])]


def imported_names(path: str, module: str, is_package: bool, known: Sequence[str]
                   ) -> List[Tuple[str, int]]:
    """(imported module, line) for every import statement anywhere in the file.

    Relative imports are resolved against ``module``; ``from X import n`` names ``X.n`` when
    that is in ``known``, else ``X``. Names outside ``known`` are returned as written (the top
    of a third-party import is enough to tell ROS from the rest).
    """
    with open(path, 'rb') as f:
        tree = ast.parse(f.read(), path)
    known = set(known)
    package = module if is_package else module.rpartition('.')[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split('.')
                base = '.'.join(parts[:len(parts) - (node.level - 1)])
                base = base + '.' + node.module if node.module else base
            else:
                base = node.module
            for a in node.names:
                sub = base + '.' + a.name
                out.append((sub if sub in known else base, node.lineno))
    return out


def import_graph(files: Dict[str, str]) -> Dict[str, Dict[str, int]]:
    """module -> {module of the package it imports: line of the first such import}."""
    graph: Dict[str, Dict[str, int]] = {}
    for module, path in files.items():
        edges: Dict[str, int] = {}
        for name, line in imported_names(path, module, path.endswith('__init__.py'), files):
            while name not in files and '.' in name:
                name = name.rpartition('.')[0]   # a name inside a module: that module
            if name in files and name != module:
                edges.setdefault(name, line)
        graph[module] = edges
    return graph


def find_cycles(graph: Dict[str, Dict[str, int]]) -> List[List[str]]:
    """One shortest cycle ``[a, b, ..., a]`` per strongly connected component with more than one
    module (Tarjan), each starting at its component's first module by name."""
    index: Dict[str, int] = {}
    low: Dict[str, int] = {}
    stack: List[str] = []
    on_stack = set()
    comps: List[List[str]] = []

    def strongconnect(v: str) -> None:
        # iterative Tarjan: (node, iterator over its successors)
        work = [(v, iter(sorted(graph.get(v, {}))))]
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        while work:
            node, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph.get(w, {})))))
                    break
                if w in on_stack:
                    low[node] = min(low[node], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on_stack.discard(w)
                        comp.append(w)
                        if w == node:
                            break
                    comps.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            strongconnect(v)
    cycles = []
    for comp in sorted(c for c in comps if len(c) > 1):
        members, start = set(comp), comp[0]
        # breadth-first from start, inside the component, back to start
        prev: Dict[str, str] = {}
        frontier = [start]
        found = None
        while frontier and found is None:
            nxt = []
            for u in frontier:
                for w in sorted(graph[u]):
                    if w not in members:
                        continue
                    if w == start:
                        found = u
                        break
                    if w not in prev:
                        prev[w] = u
                        nxt.append(w)
                if found is not None:
                    break
            frontier = nxt
        path = [start]
        u = found
        while u != start:
            path.append(u)
            u = prev[u]
        cycles.append([start] + path[:0:-1] + [start])
    return cycles


def describe_cycle(cycle: Sequence[str], graph: Dict[str, Dict[str, int]],
                   files: Dict[str, str]) -> str:
    """``a -> b (a.py:12) -> a (b.py:40)``: each step with the line of its import."""
    steps = [cycle[0]]
    for a, b in zip(cycle, cycle[1:]):
        steps.append('%s (%s:%d)' % (b, os.path.relpath(files[a], ROOT), graph[a][b]))
    return ' -> '.join(steps)


#: run by a fresh interpreter: argv = blocked prefixes, modules, source directory (all JSON)
_IMPORT_ALL = textwrap.dedent('''
    import importlib, importlib.abc, json, os, sys, traceback
    BLOCKED, MODULES, SRC = json.loads(sys.argv[1]), json.loads(sys.argv[2]), sys.argv[3]
    SRC = os.path.realpath(SRC)

    def blocked(name):
        return any(name == b or name.startswith(b + '.') for b in BLOCKED)

    class BlockRos(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if not blocked(name):
                return None
            where = '?'
            for fs in reversed(traceback.extract_stack()):
                if os.path.realpath(fs.filename).startswith(SRC + os.sep):
                    where = '%s:%d' % (os.path.relpath(os.path.realpath(fs.filename), SRC),
                                       fs.lineno)
                    break
            raise ImportError('%s is blocked (ROS absent); imported at %s' % (name, where))

    preloaded = sorted(m for m in sys.modules if blocked(m))
    sys.meta_path.insert(0, BlockRos())
    failures, elsewhere = {}, {}
    for m in MODULES:
        try:
            mod = importlib.import_module(m)
        except BaseException as exc:
            failures[m] = '%s: %s' % (type(exc).__name__, exc)
            continue
        f = os.path.realpath(getattr(mod, '__file__', '') or '')
        if not f.startswith(SRC + os.sep):
            elsewhere[m] = f
    print(json.dumps({'failures': failures, 'preloaded': preloaded, 'elsewhere': elsewhere,
                      'leaked': sorted(m for m in sys.modules if blocked(m))}))
''')


def import_without_ros(modules: Sequence[str], src: str, blocked: Sequence[str] = BLOCKED,
                       timeout: float = 300.0) -> dict:
    """Import ``modules`` one after another in a fresh interpreter whose imports of ``blocked``
    raise ImportError, with ``src`` first on its path. Returns ``failures`` (module -> error),
    ``preloaded`` (blocked modules loaded before the finder was in place), ``elsewhere``
    (modules that came from outside ``src``) and ``leaked`` (blocked modules loaded anyway)."""
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([src] + [p for p in env.get('PYTHONPATH', '').split(
        os.pathsep) if p])
    out = subprocess.run([sys.executable, '-c', _IMPORT_ALL, json.dumps(list(blocked)),
                          json.dumps(list(modules)), src], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, env=env, timeout=timeout)
    assert out.returncode == 0, out.stderr.decode('utf-8', 'replace')[-3000:]
    return json.loads(out.stdout.decode().strip().splitlines()[-1])


# ----------------------------------------------------------------------------- the package

def test_every_core_module_imports_with_ros_blocked():
    files = module_files(SRC, PACKAGE)
    core = core_modules(files)
    assert len(core) > 40 and PACKAGE + '.world.model' in core and not any(
        is_under(m, [ROS_LAYER]) for m in core)
    res = import_without_ros(core, SRC)
    assert res['preloaded'] == [], 'ROS was loaded before any core module: %s' % res['preloaded']
    assert res['failures'] == {}, 'core modules that need ROS or fail to import:\n' + '\n'.join(
        '  %s: %s' % kv for kv in sorted(res['failures'].items()))
    assert res['elsewhere'] == {}, 'imported from outside %s: %s' % (SRC, res['elsewhere'])
    assert res['leaked'] == []


def test_no_core_module_names_ros_anywhere():
    files = module_files(SRC, PACKAGE)
    bad = []
    for module in core_modules(files):
        path = files[module]
        for name, line in imported_names(path, module, path.endswith('__init__.py'), files):
            if is_under(name, list(BLOCKED) + [ROS_LAYER]):
                bad.append('%s:%d imports %s' % (os.path.relpath(path, ROOT), line, name))
    assert bad == [], 'the core imports ROS (also inside functions):\n  ' + '\n  '.join(bad)


def test_no_import_cycle():
    files = module_files(SRC, PACKAGE)
    graph = import_graph(files)
    assert graph[PACKAGE + '.detection.backend'], 'the graph missed the imports of a module'
    cycles = find_cycles(graph)
    assert cycles == [], 'import cycles (module -> imported module (file:line of the import)):' \
        '\n  ' + '\n  '.join(describe_cycle(c, graph, files) for c in cycles)


# ------------------------------------------------------------------- the checkers themselves

def write_package(root, files: Dict[str, str]) -> None:
    """Write ``{relative path: source}`` under ``root``."""
    for rel, text in files.items():
        path = os.path.join(str(root), rel)
        os.makedirs(os.path.dirname(path), exist_ok=True)
        with open(path, 'w') as f:
            f.write(textwrap.dedent(text))


PLANTED = {
    'pkg/__init__.py': '',
    'pkg/base.py': 'X = 1\n',
    'pkg/a.py': 'from .b import g\n\n\ndef f():\n    return g()\n',
    'pkg/b.py': 'def g():\n    from pkg import c  # deferred: still a dependency\n'
                '    return c.h()\n',
    'pkg/c.py': 'from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from . import a\n\n\n'
                'def h():\n    return 1\n',
    'pkg/sub/__init__.py': 'from .d import D\n',
    'pkg/sub/d.py': 'from ..base import X\nfrom pkg.sub import e\nD = X\n',
    'pkg/sub/e.py': 'import pkg.sub.d\n',
    'pkg/clean.py': 'import pkg.base\nfrom pkg import base\nfrom pkg.sub import D\n',
    'pkg/ros/__init__.py': '',
    'pkg/ros/node.py': 'import rospy\n',
    'pkg/uses_ros.py': 'import json\n\n\ndef f():\n    import pkg.ros.node\n    return json\n',
    'pkg/needs_rospy.py': 'import pkg.base\nimport sensor_msgs.msg\n',
}


def test_cycle_finder_reports_planted_cycles_with_their_path(tmp_path):
    write_package(tmp_path, PLANTED)
    files = module_files(str(tmp_path), 'pkg')
    graph = import_graph(files)
    assert graph['pkg.sub.d'] == {'pkg.base': 1, 'pkg.sub.e': 2}   # relative and absolute
    assert graph['pkg.clean'] == {'pkg.base': 1, 'pkg.sub': 3}
    cycles = find_cycles(graph)
    # relative, deferred (function-level) and TYPE_CHECKING imports close the first one
    assert cycles == [['pkg.a', 'pkg.b', 'pkg.c', 'pkg.a'], ['pkg.sub.d', 'pkg.sub.e',
                                                             'pkg.sub.d']]
    text = describe_cycle(cycles[0], graph, files)
    assert text.startswith('pkg.a -> pkg.b (') and 'b.py:2) -> pkg.a (' in text
    del graph['pkg.b']['pkg.c']
    assert find_cycles(graph) == [['pkg.sub.d', 'pkg.sub.e', 'pkg.sub.d']]


def test_ros_checks_catch_planted_ros_imports(tmp_path):
    write_package(tmp_path, PLANTED)
    files = module_files(str(tmp_path), 'pkg')
    core = core_modules(files, 'pkg.ros')
    assert 'pkg.ros.node' not in core and 'pkg.uses_ros' in core
    res = import_without_ros(core, str(tmp_path), blocked=['rospy', 'sensor_msgs', 'pkg.ros'])
    # rospy is blocked whether installed or not; the function-level import is not reached
    assert sorted(res['failures']) == ['pkg.needs_rospy'], res
    assert 'sensor_msgs is blocked (ROS absent)' in res['failures']['pkg.needs_rospy']
    assert 'pkg/needs_rospy.py:2' in res['failures']['pkg.needs_rospy']
    static = sorted(m for m in core for name, _ in imported_names(
        files[m], m, files[m].endswith('__init__.py'), files)
        if is_under(name, ['rospy', 'sensor_msgs', 'pkg.ros']))
    assert static == ['pkg.needs_rospy', 'pkg.uses_ros']
