"""support.readme.update_section: the one way README.md's generated sections (the demo's results,
the benchmark table) are rewritten."""

from support.readme import update_section

BEGIN = '<!-- demo results: begin (written by scripts/demo.py --update-readme) -->'
END = '<!-- demo results: end -->'


def test_only_the_section_between_the_markers_changes(tmp_path):
    path = tmp_path / 'README.md'
    old_begin = '<!-- demo results: begin (an older note) -->'
    path.write_text('# x\n\ntyped\n%s\nold\n%s\nafter\n%s\n' % (old_begin, END, END),
                    encoding='utf-8')
    block = '%s\nnew ≤ 3 ms\n%s' % (BEGIN, END)
    assert update_section(str(path), BEGIN, END, block)
    assert path.read_text(encoding='utf-8') == '# x\n\ntyped\n%s\nafter\n%s\n' % (block, END)
    assert not update_section(str(path), BEGIN, END, block)      # the same block: no change


def test_without_markers_the_heading_decides(tmp_path):
    path = tmp_path / 'README.md'
    path.write_text('# x\n\n## Results\n\n- typed\n', encoding='utf-8')
    block = '%s\nT\n%s' % (BEGIN, END)
    assert not update_section(str(path), BEGIN, END, block)      # no heading: left as it is
    assert path.read_text(encoding='utf-8') == '# x\n\n## Results\n\n- typed\n'
    assert update_section(str(path), BEGIN, END, block, heading='## Results')
    assert path.read_text(encoding='utf-8') == '# x\n\n## Results\n\n%s\n\n- typed\n' % block
    other = tmp_path / 'OTHER.md'
    other.write_text('# y\n', encoding='utf-8')
    assert update_section(str(other), BEGIN, END, block, heading='## Results')
    assert other.read_text(encoding='utf-8') == '# y\n\n## Results\n\n%s\n' % block
