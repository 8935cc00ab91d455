"""The test tiers (test/tiers.py): every test module is classified, every marker it uses is registered, every
single test it names exists, and collection gives the tests their markers."""
import configparser
import re
from pathlib import Path

import tiers

TEST_DIR = Path(__file__).resolve().parent


def registered_markers():
    config = configparser.ConfigParser()
    config.read(TEST_DIR.parent / 'pytest.ini')
    return {line.split(':', 1)[0].strip() for line in config['pytest']['markers'].splitlines() if line.strip()}


def unclassified(test_dir: Path, table: dict):
    """Test modules of ``test_dir`` missing from ``table``, and entries of it with no module."""
    modules = {path.stem for path in test_dir.glob('test_*.py')}
    return sorted(modules - set(table)), sorted(set(table) - modules)


def missing_tests(test_dir: Path, table: dict):
    """(module, test) of ``table`` whose module defines no such test function."""
    missing = []
    for module, tests in table.items():
        text = (test_dir / f'{module}.py').read_text(encoding='utf-8')
        missing += [(module, name) for name in tests if not re.search(rf'^\s*def {re.escape(name)}\(', text, re.M)]
    return missing


def test_every_test_module_is_in_the_table():
    assert unclassified(TEST_DIR, tiers.MODULE_MARKERS) == ([], [])


def test_every_marker_of_the_table_is_registered():
    used = {m for markers in tiers.MODULE_MARKERS.values() for m in markers}
    used |= {m for tests in tiers.TEST_MARKERS.values() for markers in tests.values() for m in markers}
    assert used and used <= registered_markers()


def test_every_single_test_of_the_table_exists():
    assert set(tiers.TEST_MARKERS) <= set(tiers.MODULE_MARKERS)
    assert missing_tests(TEST_DIR, tiers.TEST_MARKERS) == []


def test_the_checks_see_a_new_module_and_a_renamed_test(tmp_path):
    (tmp_path / 'test_old.py').write_text('def test_kept():\n    pass\n')
    (tmp_path / 'test_new.py').write_text('def test_anything():\n    pass\n')
    assert unclassified(tmp_path, {'test_old': (), 'test_gone': ()}) == (['test_new'], ['test_gone'])
    assert missing_tests(tmp_path, {'test_old': {'test_kept': (), 'test_renamed': ()}}) == [
        ('test_old', 'test_renamed')]


class _Item:
    def __init__(self, path, originalname):
        self.path, self.originalname, self.markers = Path(path), originalname, []

    def add_marker(self, name):
        self.markers.append(name)


def test_collection_gives_each_test_its_modules_markers_and_its_own():
    import conftest
    items = [_Item('test/test_two_hosts.py', 'test_link_fault_in_real_time'),
             _Item('test/test_node_parameters.py', 'test_a_started_node_logs_one_info_line_with_what_it_runs'),
             _Item('test/test_node_parameters.py', 'test_descriptors_carry_range_description_and_read_only'),
             _Item('test/test_ukf.py', 'test_anything')]
    conftest.pytest_collection_modifyitems(None, items)
    assert [item.markers for item in items] == [['slow', 'integration'], ['slow', 'integration'], [], []]
