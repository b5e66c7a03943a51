"""The README's pictures in ``docs/``: small copies of the pictures the tools write.

A tool writes its picture at full size where its other outputs go (``demo_output/...``);
:func:`docs_picture` puts a copy into ``docs/`` scaled to at most ``max_width`` pixels and
reduced to a palette of at most ``colours`` colours (Pillow's median cut, deterministic), so the
repository's pictures stay a few hundred kB in all.
"""

from __future__ import annotations

import os

from support import ROOT

#: where the README's pictures live
DOCS_DIR = os.path.join(ROOT, 'docs')


def docs_picture(source: str, name: str, max_width: int = 1000, colours: int = 256,
                 docs_dir: str = DOCS_DIR) -> str:
    """Copy the PNG ``source`` to ``<docs_dir>/<name>`` (scaled down to ``max_width`` pixels wide
    if wider, Lanczos, aspect kept; palette of at most ``colours`` colours). Returns the path
    written."""
    from PIL import Image
    img = Image.open(source).convert('RGB')
    if img.width > max_width:
        img = img.resize((max_width, round(img.height * max_width / img.width)),
                         Image.LANCZOS)
    os.makedirs(docs_dir, exist_ok=True)
    path = os.path.join(docs_dir, name)
    img.quantize(colours, method=Image.MEDIANCUT, dither=Image.NONE).save(
        path, optimize=True)
    return path
