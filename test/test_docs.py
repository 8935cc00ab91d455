"""The documentation stays short, linked and self-contained.

* README.md has at most 220 lines (a newcomer reads it in five minutes; the rest lives in docs/).
* Every relative link or image in README.md and docs/**/*.md points at a file or folder of the repository.
* No markdown page, and no source, config or script file, refers to design notes or papers kept outside the
  repository (the project states its facts in its own words).

The checkers are plain functions; the last tests feed them broken inputs, so each check is shown to fail.
"""
import re
from pathlib import Path


REPO = Path(__file__).resolve().parents[1]
README_MAX_LINES = 220

# Built from parts so that this file does not match itself.
FORBIDDEN = ('DESIGN' + '.md', '../' + 'shared', '/work/' + 'shared')

_FENCE = re.compile(r'^\s*(```|~~~)')
_CODE_SPAN = re.compile(r'(`+)(?:(?!\1).)+?\1')
_INLINE_LINK = re.compile(r'!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+"[^"]*")?\s*\)')
_REFERENCE_DEF = re.compile(r'^\s{0,3}\[[^\]]+\]:\s*<?(\S+?)>?(?:\s+.*)?$')
_HTML_REF = re.compile(r'''<(?:a|img)\b[^>]*?\b(?:href|src)\s*=\s*["']([^"']+)["']''', re.IGNORECASE)
_EXTERNAL = re.compile(r'^(?:[a-zA-Z][a-zA-Z0-9+.-]*:|//|#)')   # http:, mailto:, //host, #anchor


def markdown_files(root: Path):
    """README.md and every markdown file under docs/ (paper_report included)."""
    files = [root / 'README.md']
    files += sorted((root / 'docs').rglob('*.md'))
    return [f for f in files if f.is_file()]


def link_targets(text: str):
    """(line number, target) of every link, image and reference definition outside code blocks and spans."""
    found, fenced = [], False
    for number, line in enumerate(text.splitlines(), 1):
        if _FENCE.match(line):
            fenced = not fenced
            continue
        if fenced:
            continue
        reference = _REFERENCE_DEF.match(line)
        if reference:
            found.append((number, reference.group(1)))
            continue
        prose = _CODE_SPAN.sub('', line)
        found += [(number, m.group(1)) for m in _INLINE_LINK.finditer(prose)]
        found += [(number, m.group(1)) for m in _HTML_REF.finditer(prose)]
    return found


def broken_links(path: Path, root: Path):
    """Relative links of the markdown file ``path`` that do not resolve to a path inside ``root``."""
    problems = []
    for number, target in link_targets(path.read_text(encoding='utf-8')):
        if _EXTERNAL.match(target):
            continue
        relative = target.split('#', 1)[0].split('?', 1)[0]
        if not relative:
            continue
        resolved = (path.parent / relative).resolve()
        inside = resolved == root.resolve() or root.resolve() in resolved.parents
        if not inside or not resolved.exists():
            problems.append(f'{path.relative_to(root)}:{number}: {target}')
    return problems


def forbidden_mentions(path: Path, root: Path):
    """Lines of ``path`` that mention a file kept outside the repository."""
    problems = []
    for number, line in enumerate(path.read_text(encoding='utf-8', errors='replace').splitlines(), 1):
        for word in FORBIDDEN:
            if word.lower() in line.lower():
                problems.append(f'{path.relative_to(root)}:{number}: mentions {word}')
    return problems


def source_files(root: Path):
    """The project's own text files besides the markdown pages: code, configuration, scripts, packaging."""
    patterns = ('rukf_ros/**/*.py', 'test/**/*.py', 'benchmarks/**/*.py', 'config/*.yaml', 'scripts/*',
                'setup.py', 'setup.cfg', 'package.xml', 'ruff.toml', 'requirements.in')
    files = set()
    for pattern in patterns:
        files.update(p for p in root.glob(pattern) if p.is_file())
    return sorted(files)


def readme_lines(root: Path) -> int:
    return len((root / 'README.md').read_text(encoding='utf-8').splitlines())


def test_readme_is_short():
    lines = readme_lines(REPO)
    assert lines <= README_MAX_LINES, f'README.md has {lines} lines (at most {README_MAX_LINES}): move detail to docs/'


def test_docs_exist_and_are_found():
    names = {p.relative_to(REPO).as_posix() for p in markdown_files(REPO)}
    assert {'README.md', 'docs/architecture.md', 'docs/algorithms.md', 'docs/bags.md',
            'docs/benchmarks.md', 'docs/paper_report/report.md'} <= names


def test_every_relative_link_resolves():
    problems = [p for f in markdown_files(REPO) for p in broken_links(f, REPO)]
    assert not problems, 'links to paths that do not exist in the repository:\n' + '\n'.join(problems)


def test_readme_links_into_docs():
    targets = {t for _, t in link_targets((REPO / 'README.md').read_text(encoding='utf-8'))}
    for page in ('docs/ros_interface.md', 'docs/launch.md', 'docs/algorithms.md', 'docs/bags.md',
                 'docs/benchmarks.md', 'docs/architecture.md', 'docs/paper_report/report.md'):
        assert page in targets, f'README.md does not link {page}'


def test_nothing_refers_outside_the_repository():
    files = markdown_files(REPO) + [f for f in source_files(REPO) if f != Path(__file__).resolve()]
    problems = [p for f in files for p in forbidden_mentions(f, REPO)]
    assert not problems, '\n'.join(problems)


# The checks above can fail: the same functions on broken inputs.

def _write(root: Path, name: str, text: str) -> Path:
    path = root / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding='utf-8')
    return path


def test_broken_links_are_found(tmp_path):
    _write(tmp_path, 'docs/figures/a.png', 'png')
    _write(tmp_path, 'docs/other.md', '# other\n')
    page = _write(tmp_path, 'docs/page.md', '\n'.join([
        'fine: [other](other.md), [anchor](other.md#section), ![fig](figures/a.png), [web](https://x.org/y.md)',
        'fine: [top](#here), [up](../docs/other.md), `[code](not_checked.md)`',
        'broken: [gone](missing.md)',
        'broken: ![gone figure](figures/b.png "title")',
        'broken: [escapes](../../outside.md)',
        '[ref]: nowhere/ref.md',
        '<img src="figures/c.png">',
        '```',
        '[in a code block](not_checked_either.md)',
        '```',
    ]))
    problems = broken_links(page, tmp_path)
    assert [p.split(': ', 1)[1] for p in problems] == [
        'missing.md', 'figures/b.png', '../../outside.md', 'nowhere/ref.md', 'figures/c.png']
    assert problems[0].startswith('docs/page.md:3:')


def test_forbidden_mentions_are_found(tmp_path):
    page = _write(tmp_path, 'docs/page.md', 'as the ' + 'design' + '.md says\nsee ../' + 'shared/paper\nclean line\n')
    assert [p.split(': ', 1)[0] for p in forbidden_mentions(page, tmp_path)] == ['docs/page.md:1', 'docs/page.md:2']


def test_long_readme_is_found(tmp_path):
    _write(tmp_path, 'README.md', 'line\n' * (README_MAX_LINES + 1))
    assert readme_lines(tmp_path) == README_MAX_LINES + 1 > README_MAX_LINES
