"""Every public function, method and class of ``src/semantic_mapping`` has a docstring.

Public: a ``def`` / ``async def`` / ``class`` whose name does not start with ``_``, at module
level or in the body of a public class (nested public classes included). Functions defined
inside functions, and everything inside a private class, are not public. The walk is static
(:mod:`ast`), so it needs no ROS and sees modules that cannot be imported here.

The last test checks the checker on a small package written to ``tmp_path``.
"""

import ast
import os
import textwrap
from typing import Iterator, List, Sequence, Tuple

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.realpath(__file__))))
PACKAGE_DIR = os.path.join(ROOT, 'src', 'semantic_mapping')

_DEFS = (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)


def python_files(top: str) -> List[str]:
    """Every ``.py`` file under ``top``, sorted (``__pycache__`` skipped)."""
    out = []
    for dirpath, dirnames, filenames in os.walk(top):
        dirnames[:] = sorted(d for d in dirnames if d != '__pycache__')
        out += [os.path.join(dirpath, f) for f in sorted(filenames) if f.endswith('.py')]
    return out


def public_definitions(body: Sequence[ast.stmt], prefix: str = ''
                       ) -> Iterator[Tuple[str, ast.AST]]:
    """(qualified name, node) of each public def/class in ``body`` and in its public classes."""
    for node in body:
        if isinstance(node, _DEFS) and not node.name.startswith('_'):
            name = prefix + node.name
            yield name, node
            if isinstance(node, ast.ClassDef):
                yield from public_definitions(node.body, name + '.')


def missing_docstrings(top: str, relative_to: str) -> Tuple[List[str], int]:
    """``'file:line: name'`` (file relative to ``relative_to``) of each public definition under
    ``top`` without a docstring, and the number of public definitions checked."""
    missing, checked = [], 0
    for path in python_files(top):
        with open(path, 'r', encoding='utf-8') as f:
            tree = ast.parse(f.read(), filename=path)
        rel = os.path.relpath(path, relative_to)
        for name, node in public_definitions(tree.body):
            checked += 1
            if ast.get_docstring(node) is None:
                missing.append('%s:%d: %s' % (rel, node.lineno, name))
    return missing, checked


def test_every_public_definition_has_a_docstring():
    missing, checked = missing_docstrings(PACKAGE_DIR, ROOT)
    assert checked > 300, 'only %d public definitions found under %s' % (checked, PACKAGE_DIR)
    assert not missing, ('%d public function(s)/class(es) without a docstring (say what it does '
                         'or returns, with shapes, dtypes and units):\n  %s'
                         % (len(missing), '\n  '.join(missing)))


def test_checker_finds_exactly_the_undocumented_public_definitions(tmp_path):
    pkg = tmp_path / 'pkg'
    (pkg / 'sub').mkdir(parents=True)
    (pkg / '__init__.py').write_text('"""A package."""\n')
    (pkg / 'sub' / 'mod.py').write_text(textwrap.dedent('''\
        def documented():
            """Yes."""

        def bare():
            def inner():          # inside a function: not public
                pass
            return inner

        async def bare_async():
            pass

        def _private():
            pass

        class Public:
            """A class."""

            attr = 1

            def method(self):
                pass

            @property
            def prop(self):
                return 1

            def _helper(self):
                pass

            class Nested:
                def deep(self):
                    """Documented."""

        class Bare:
            pass

        class _Hidden:
            def method(self):
                pass
        '''))
    missing, checked = missing_docstrings(str(pkg), str(tmp_path))
    where = os.path.join('pkg', 'sub', 'mod.py')
    assert missing == ['%s:%d: %s' % (where, line, name) for line, name in [
        (4, 'bare'), (9, 'bare_async'), (20, 'Public.method'), (24, 'Public.prop'),
        (30, 'Public.Nested'), (34, 'Bare')]]
    assert checked == 9    # the six above, documented, Public and Public.Nested.deep
