"""The package's layers, read from the source (ast): every import of one layer package by another must be
allowed by the table below (imports point down only), the packages' import graph has no cycle, and the
numerical core and the storage never import ROS (rclpy or message packages).

Layers, lowest first: settings (the declarations every layer validates with; standard library only) -> the
numerical core (estimation, dynamics, control) -> motor_estimator -> experiment;
cdr (hand-written message codecs) -> bag (storage; the recorder node writes with it) -> nodes -> runner ->
bag_tools (play, replay, plot and the CLI may use the nodes and the motor estimator).
command_line (argparse types and parsers, no ROS) sits below the three that have command lines: experiment,
runner and bag_tools.

The table below is the one source: docs/architecture.md's layer table must say the same (checked here)."""
import ast
import re
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / 'rukf_ros'
ARCHITECTURE = PACKAGE.parent / 'docs' / 'architecture.md'
CORE = {'estimation', 'dynamics', 'control'}
#: The declarations (Setting, setting(), validate_fields): below everything, so each layer declares its ranges once.
SETTINGS = {'settings'}

#: Layer package -> the layer packages it may import.
ALLOWED = {
    'settings': set(),
    'estimation': set(),
    'dynamics': SETTINGS | {'estimation'},
    'control': SETTINGS | {'estimation', 'dynamics'},
    'motor_estimator': SETTINGS | CORE,
    'command_line': set(),
    'experiment': SETTINGS | CORE | {'motor_estimator', 'command_line'},
    'cdr': set(),
    'bag': {'cdr'},
    'nodes': SETTINGS | CORE | {'motor_estimator', 'cdr', 'bag'},
    'runner': SETTINGS | CORE | {'motor_estimator', 'experiment', 'cdr', 'bag', 'nodes', 'command_line'},
    'bag_tools': SETTINGS | CORE | {'motor_estimator', 'experiment', 'cdr', 'bag', 'nodes', 'command_line'},
}
#: Packages that must run without ROS installed.
ROS_FREE = SETTINGS | CORE | {'motor_estimator', 'command_line', 'experiment', 'cdr', 'bag'}
ROS_MODULES = {'rclpy', 'rcl_interfaces', 'rosidl_runtime_py', 'sensor_msgs', 'std_msgs', 'builtin_interfaces',
               'rosgraph_msgs', 'diagnostic_msgs', 'launch', 'launch_ros', 'rosbag2_py'}


def imported_modules(path: Path, module: str):
    """Absolute names of every module ``path`` (the module ``module``) imports, at any depth (also inside
    functions), relative imports resolved."""
    tree = ast.parse(path.read_text(encoding='utf8'), filename=str(path))
    package = module.split('.') if path.name == '__init__.py' else module.split('.')[:-1]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1]
                target = '.'.join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            yield target
            for alias in node.names:   # ``from rukf_ros import nodes`` imports a package
                yield f'{target}.{alias.name}'


def package_imports(root: Path = PACKAGE):
    """``[(source file, importing layer, imported module)]`` for every module under ``root``."""
    found = []
    for path in sorted(root.rglob('*.py')):
        parts = path.relative_to(root.parent).with_suffix('').parts
        module = '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)
        layer = parts[1] if len(parts) > 2 else None
        for name in imported_modules(path, module):
            found.append((path, layer, name))
    return found


def violations(imports, allowed=ALLOWED):
    """Imports of a layer package the table does not allow (``[(file, layer, imported layer)]``)."""
    bad = set()
    for path, layer, name in imports:
        parts = name.split('.')
        if parts[0] != 'rukf_ros' or len(parts) < 2 or layer is None:
            continue
        target = parts[1]
        if target in allowed and target != layer and target not in allowed[layer]:
            bad.add((path, layer, target))
    return sorted(bad)


def layer_graph(imports):
    graph = {layer: set() for layer in ALLOWED}
    for _, layer, name in imports:
        parts = name.split('.')
        if layer in graph and parts[0] == 'rukf_ros' and len(parts) > 1 and parts[1] in graph and parts[1] != layer:
            graph[layer].add(parts[1])
    return graph


def find_cycle(graph):
    """A list of layers forming a cycle, or None."""
    state = {}

    def visit(node, trail):
        state[node] = 'open'
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 'open':
                return trail[trail.index(nxt):] + [nxt]
            if nxt not in state:
                cycle = visit(nxt, trail + [nxt])
                if cycle:
                    return cycle
        state[node] = 'done'
        return None

    for node in sorted(graph):
        if node not in state:
            cycle = visit(node, [node])
            if cycle:
                return cycle
    return None


_TABLE_START = '<!-- layer table: checked against test/test_layering.py (ALLOWED, ROS_FREE) -->'
_TABLE_END = '<!-- end of layer table -->'
_NAME = re.compile(r'`([a-z_]+)`')


def documented_layers(text: str):
    """The layer table of docs/architecture.md as ``[(package, {packages it may import}, ros_free)]``, in
    its row order. Parenthesised remarks in a cell are prose, not names."""
    if _TABLE_START not in text or _TABLE_END not in text:
        raise ValueError('docs/architecture.md has no layer table between its markers')
    body = text.split(_TABLE_START, 1)[1].split(_TABLE_END, 1)[0]
    rows = []
    for line in body.strip().splitlines()[2:]:           # after the header and the |---| line
        cells = [c.strip() for c in line.strip().strip('|').split('|')]
        if len(cells) != 4:
            raise ValueError(f'layer table row without 4 cells: {line!r}')
        package = _NAME.findall(cells[1])
        imports = set(_NAME.findall(re.sub(r'\([^)]*\)', '', cells[2])))
        rows.append((package[0] if package else cells[1], imports, cells[3] == 'no'))
    return rows


def table_disagreements(rows, allowed=ALLOWED, ros_free=ROS_FREE):
    """Where the documented rows differ from the table of this module (``[message]``, empty if none)."""
    problems = []
    documented = [package for package, _, _ in rows]
    for package in sorted(set(allowed) - set(documented)):
        problems.append(f'{package}: not in the documented table')
    seen = set()
    for package, imports, free in rows:
        if package not in allowed:
            problems.append(f'{package}: documented but not a layer package')
            continue
        if imports != allowed[package]:
            problems.append(f'{package}: documented imports {sorted(imports)}, allowed {sorted(allowed[package])}')
        if imports - seen:
            problems.append(f'{package}: imports {sorted(imports - seen)} listed below it (lowest first)')
        if free != (package in ros_free):
            problems.append(f'{package}: documented ROS use disagrees ({"no" if free else "ROS"} documented)')
        seen.add(package)
    return problems


@pytest.fixture(scope='module')
def imports():
    return package_imports()


def test_every_layer_package_is_in_the_table(imports):
    layers = {p.name for p in PACKAGE.iterdir() if p.is_dir() and (p / '__init__.py').exists()}
    assert layers == set(ALLOWED)
    assert len(imports) > 300   # the walk sees the package


def test_imports_point_down_only(imports):
    bad = violations(imports)
    assert not bad, '\n'.join(f'{p.relative_to(PACKAGE.parent)}: {layer} imports {target}' for p, layer, target in bad)


def test_the_layer_graph_has_no_cycle(imports):
    assert find_cycle(layer_graph(imports)) is None
    assert find_cycle(ALLOWED) is None    # the table itself is a hierarchy


def test_the_core_and_the_storage_never_import_ros(imports):
    bad = [(p, name) for p, layer, name in imports if layer in ROS_FREE and name.split('.')[0] in ROS_MODULES]
    assert not bad, bad


def test_the_declarations_need_only_the_standard_library(imports):
    # Every layer imports them, the numerical core too: numpy or ROS here would reach everything.
    outside = [(p, name) for p, layer, name in imports if layer == 'settings'
               and name.split('.')[0] not in sys.stdlib_module_names and not name.startswith('rukf_ros.settings')]
    assert [layer for _, layer, _ in imports].count('settings') > 5 and not outside, outside


def test_the_checks_catch_what_they_are_for(tmp_path):
    # A package with an upward import (the bag storage using a node), a relative one from the core into the
    # estimator, and ROS in the core: each is found.
    root = tmp_path / 'rukf_ros'
    for layer in ('bag', 'nodes', 'dynamics', 'motor_estimator'):
        (root / layer).mkdir(parents=True)
        (root / layer / '__init__.py').write_text('')
    (root / '__init__.py').write_text('')
    (root / 'bag' / 'writer.py').write_text('def f():\n    from rukf_ros.nodes.qos import DATA_QOS\n')
    (root / 'dynamics' / 'model.py').write_text('from ..motor_estimator import input_rules\nimport rclpy\n')
    found = package_imports(root)
    assert sorted((layer, target) for _, layer, target in violations(found)) == [
        ('bag', 'nodes'), ('dynamics', 'motor_estimator')]
    assert [name for _, layer, name in found if layer == 'dynamics' and name == 'rclpy'] == ['rclpy']
    assert find_cycle({'bag': {'nodes'}, 'nodes': {'bag'}}) in (['bag', 'nodes', 'bag'], ['nodes', 'bag', 'nodes'])


def test_the_architecture_page_states_this_table():
    problems = table_disagreements(documented_layers(ARCHITECTURE.read_text(encoding='utf8')))
    assert not problems, 'docs/architecture.md disagrees with test_layering.ALLOWED:\n' + '\n'.join(problems)


def test_a_stale_architecture_table_is_found():
    rows = documented_layers(ARCHITECTURE.read_text(encoding='utf8'))
    # A layer missing (the stale page had no cdr), an import dropped, a row out of order, ROS claimed.
    no_cdr = [(p, i - {'cdr'}, f) for p, i, f in rows if p != 'cdr']
    assert 'cdr: not in the documented table' in table_disagreements(no_cdr)
    assert any(m.startswith('bag: documented imports') for m in table_disagreements(no_cdr))
    swapped = [r for r in rows if r[0] != 'estimation'] + [r for r in rows if r[0] == 'estimation']
    assert any(m.startswith('dynamics: imports') for m in table_disagreements(swapped))
    ros = [(p, i, False if p == 'bag' else f) for p, i, f in rows]
    assert table_disagreements(ros) == ['bag: documented ROS use disagrees (ROS documented)']
    with pytest.raises(ValueError, match='no layer table'):
        documented_layers('# a page without the table')
