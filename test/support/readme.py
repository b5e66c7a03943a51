"""Generated sections of a markdown file (README.md): the demo's results
(``scripts/demo.py --update-readme``) and the benchmark table (``bench/report.py``).

A section lies between a begin marker, an HTML comment such as ``<!-- bench:begin (generated
by ...) -->``, and an end marker; what is outside the markers is never touched.
"""

from __future__ import annotations

from typing import Optional


def update_section(path: str, begin: str, end: str, block: str,
                   heading: Optional[str] = None) -> bool:
    """Replace a generated section of the UTF-8 text file ``path`` with ``block``.

    Args:
        begin, end: the markers. The old begin marker is found by its text up to `` (`` (so a
            changed note in parentheses still matches), the end marker exactly, after it.
        block: the new section, markers included (``begin + ... + end``).
        heading: where a file without the markers gets the block: right under this line
            (e.g. ``'## Benchmarks'``), or, without such a line, at the end under a new one.
            None: a file without the markers is left as it is.

    Returns:
        Whether the file changed.
    """
    with open(path, encoding='utf-8') as f:
        text = f.read()
    key = begin.split(' (')[0]
    start = text.find(key)
    stop = text.find(end, start) if start >= 0 else -1
    if start >= 0 and stop >= 0:
        new = text[:start] + block + text[stop + len(end):]
    elif heading is None:
        return False
    elif '\n%s\n' % heading in text:
        i = text.index('\n%s\n' % heading) + len(heading) + 2
        new = text[:i] + '\n' + block + '\n' + text[i:]
    else:
        new = text.rstrip('\n') + '\n\n%s\n\n' % heading + block + '\n'
    if new != text:
        with open(path, 'w', encoding='utf-8') as f:
            f.write(new)
    return new != text
