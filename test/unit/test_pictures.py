"""The README's copies of pictures (support.pictures): scaled to the width, a small palette, the
same bytes for the same picture."""

import numpy as np
from PIL import Image

from support.pictures import docs_picture


def test_a_wide_picture_is_scaled_and_reduced_to_a_palette(tmp_path):
    rng = np.random.default_rng(0)
    src = tmp_path / 'big.png'
    Image.fromarray(rng.integers(0, 256, (300, 2000, 3), dtype=np.uint8)).save(str(src))
    path = docs_picture(str(src), 'small.png', max_width=500, colours=64,
                        docs_dir=str(tmp_path / 'docs'))
    out = Image.open(path)
    assert out.size == (500, 75) and out.mode == 'P'
    assert len(out.getcolors(256)) <= 64
    again = docs_picture(str(src), 'again.png', max_width=500, colours=64,
                         docs_dir=str(tmp_path / 'docs'))
    assert open(path, 'rb').read() == open(again, 'rb').read()


def test_a_narrow_picture_keeps_its_size_and_colours(tmp_path):
    img = np.zeros((40, 60, 3), np.uint8)
    img[:, 20:40] = (31, 119, 180)
    img[:, 40:] = (255, 127, 14)
    Image.fromarray(img).save(str(tmp_path / 'x.png'))
    out = Image.open(docs_picture(str(tmp_path / 'x.png'), 'x.png', docs_dir=str(tmp_path / 'd')))
    assert out.size == (60, 40)
    assert np.array_equal(np.asarray(out.convert('RGB')), img)
