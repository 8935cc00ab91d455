"""The documentation stays short, linked and self-contained.

* README.md has at most 220 lines and 900 words (a newcomer reads it in five minutes; the rest lives in docs/).
* The README's test command is the one CI runs (.ci/run), and both of its commands are the repository's scripts.
* The README's Python example runs, prints what the README says it prints, and its estimate is the truth
  within its own error bars.
* Every relative link or image in README.md and docs/**/*.md points at a file or folder of the repository.
* No markdown page, and no source, config or script file, refers to design notes or papers kept outside the
  repository (the project states its facts in its own words).

The checkers are plain functions; the last tests feed them broken inputs, so each check is shown to fail.
"""
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
README_MAX_LINES = 220
README_MAX_WORDS = 900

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
                'setup.py', 'setup.cfg', 'package.xml', 'ruff.toml', 'mypy.ini', 'requirements.in')
    files = set()
    for pattern in patterns:
        files.update(p for p in root.glob(pattern) if p.is_file())
    return sorted(files)


def readme_lines(root: Path) -> int:
    return len((root / 'README.md').read_text(encoding='utf-8').splitlines())


def readme_words(root: Path) -> int:
    return len((root / 'README.md').read_text(encoding='utf-8').split())


def fenced_blocks(text: str, language: str):
    """The contents of every fenced code block opened with ``language`` (```python), in order."""
    blocks, current = [], None
    for line in text.splitlines():
        if current is None and re.match(rf'^\s*```{language}\s*$', line):
            current = []
        elif current is not None and re.match(r'^\s*```\s*$', line):
            blocks.append('\n'.join(current) + '\n')
            current = None
        elif current is not None:
            current.append(line)
    return blocks


def section(text: str, heading: str) -> str:
    """The markdown of the ``## heading`` section, up to the next heading of that level."""
    match = re.search(rf'^## {re.escape(heading)}\s*$(.*?)(?=^## |\Z)', text, re.MULTILINE | re.DOTALL)
    if match is None:
        raise ValueError(f'no section "## {heading}"')
    return match.group(1)


def readme_commands(text: str):
    """The commands of the README's "Two commands" block (comments dropped): ``[command, ...]``."""
    blocks = fenced_blocks(section(text, 'Two commands'), 'bash')
    if len(blocks) != 1:
        raise ValueError(f'"Two commands" holds {len(blocks)} bash blocks, not one')
    return [line.split('#', 1)[0].strip() for line in blocks[0].splitlines() if line.split('#', 1)[0].strip()]


def ci_command(run_script: str) -> str:
    """The command .ci/run hands over to (its ``exec`` line)."""
    lines = [line.strip() for line in run_script.splitlines() if line.strip().startswith('exec ')]
    if len(lines) != 1:
        raise ValueError(f'.ci/run has {len(lines)} exec lines, not one')
    return lines[0][len('exec '):].strip()


def command_problems(text: str, run_script: str, root: Path):
    """Where the README's two commands and CI disagree (``[message]``)."""
    commands = readme_commands(text)
    problems = []
    if len(commands) != 2:
        problems.append(f'"Two commands" lists {len(commands)} commands: {commands}')
    tests = [c for c in commands if c.split()[0].endswith('test.sh')]
    ci = ci_command(run_script)
    if tests != [ci]:
        problems.append(f'CI runs {ci!r}, the README gives {tests} as the test command')
    for command in commands:
        script = root / command.split()[0]
        if not script.is_file():
            problems.append(f'{command.split()[0]}: no such script')
    return problems


def test_readme_is_short():
    lines = readme_lines(REPO)
    assert lines <= README_MAX_LINES, f'README.md has {lines} lines (at most {README_MAX_LINES}): move detail to docs/'


def test_readme_is_read_in_five_minutes():
    words = readme_words(REPO)
    assert words <= README_MAX_WORDS, f'README.md has {words} words (at most {README_MAX_WORDS}): move detail to docs/'


def test_the_readme_test_command_is_what_ci_runs():
    problems = command_problems((REPO / 'README.md').read_text(encoding='utf-8'),
                                (REPO / '.ci' / 'run').read_text(encoding='utf-8'), REPO)
    assert not problems, '\n'.join(problems)


def test_the_readme_example_prints_what_the_readme_says():
    text = (REPO / 'README.md').read_text(encoding='utf-8')
    examples = section(text, 'The estimator in Python')
    code, = fenced_blocks(examples, 'python')
    printed, = fenced_blocks(examples, 'text')
    assert len(code.strip().splitlines()) <= 15, 'the example is meant to be about ten lines'
    run = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=600, cwd=REPO)
    assert run.returncode == 0, run.stderr
    assert run.stdout == printed, f'the example prints\n{run.stdout}\nthe README says\n{printed}'
    # And what it prints is right: the estimate is the simulated truth within 3 of its own std (and 5 %).
    true = re.search(r'alpha true\s+\(([^)]*)\)', run.stdout).group(1)
    estimate, std = re.search(r'alpha estimate\s+\[([^\]]*)\]\s*\+-\s*\[([^\]]*)\]', run.stdout).groups()
    true, estimate, std = (np.array(v.replace(',', ' ').split(), dtype=float) for v in (true, estimate, std))
    from rukf_ros.dynamics import MotorParameters
    np.testing.assert_array_equal(true, MotorParameters().alpha)
    assert np.all(np.abs(estimate - true) <= 3 * std) and np.all(np.abs(estimate - true) <= 0.05 * true)


def test_docs_exist_and_are_found():
    names = {p.relative_to(REPO).as_posix() for p in markdown_files(REPO)}
    assert {'README.md', 'docs/architecture.md', 'docs/algorithms.md', 'docs/bags.md',
            'docs/benchmarks.md', 'docs/paper_report/report.md', 'docs/overview.md', 'docs/install.md',
            'docs/robot.md'} <= names


def test_every_relative_link_resolves():
    problems = [p for f in markdown_files(REPO) for p in broken_links(f, REPO)]
    assert not problems, 'links to paths that do not exist in the repository:\n' + '\n'.join(problems)


def test_readme_links_into_docs():
    targets = {t for _, t in link_targets((REPO / 'README.md').read_text(encoding='utf-8'))}
    for page in ('docs/ros_interface.md', 'docs/launch.md', 'docs/algorithms.md', 'docs/bags.md',
                 'docs/benchmarks.md', 'docs/architecture.md', 'docs/paper_report/report.md',
                 'docs/overview.md', 'docs/install.md', 'docs/robot.md', 'docs/testing.md'):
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


def test_long_readme_in_words_is_found(tmp_path):
    _write(tmp_path, 'README.md', 'word ' * (README_MAX_WORDS + 1))
    assert readme_words(tmp_path) == README_MAX_WORDS + 1 > README_MAX_WORDS


def test_a_readme_command_ci_does_not_run_is_found(tmp_path):
    _write(tmp_path, 'scripts/main.sh', '')
    _write(tmp_path, 'scripts/test.sh', '')
    readme = '## Two commands\n\n```bash\nscripts/main.sh   # main\nscripts/test.sh   # tests\n```\n## Next\n'
    ci = '#!/usr/bin/env bash\nexec scripts/test.sh\n'
    assert command_problems(readme, ci, tmp_path) == []
    assert command_problems(readme, ci.replace('test.sh', 'test.sh --fast'), tmp_path) == [
        "CI runs 'scripts/test.sh --fast', the README gives ['scripts/test.sh'] as the test command"]
    assert command_problems(readme.replace('main.sh', 'run.sh'), ci, tmp_path) == ['scripts/run.sh: no such script']
    assert command_problems(readme.replace('scripts/main.sh   # main\n', ''), ci, tmp_path) == [
        '"Two commands" lists 1 commands: [\'scripts/test.sh\']']


def test_fenced_blocks_and_sections_are_read(tmp_path):
    text = '## A\n```python\nprint(1)\n```\n```text\n1\n```\n## B\n```python\nprint(2)\n```\n'
    assert fenced_blocks(section(text, 'A'), 'python') == ['print(1)\n']
    assert fenced_blocks(section(text, 'A'), 'text') == ['1\n']
    assert fenced_blocks(section(text, 'B'), 'python') == ['print(2)\n']
    try:
        section(text, 'C')
    except ValueError as exc:
        assert 'no section' in str(exc)
    else:
        raise AssertionError('a missing section was not found')
