"""rukf-closed-loop --prefix NODE=COMMAND: parsed into argv words per node; bad input is one clear error."""
import pytest

from rukf_ros.runner.orchestration import parse_prefixes


def test_prefixes_split_like_a_shell():
    assert parse_prefixes(['motor_sim=ip netns exec "host a"', 'recorder=nice -n 5']) == {
        'motor_sim': ['ip', 'netns', 'exec', 'host a'], 'recorder': ['nice', '-n', '5']}


@pytest.mark.parametrize('item', ['motor_sim', 'motor_sim=', 'planner=nice', '=nice', 'motor_sim=   '])
def test_bad_prefix_names_what_is_expected(item):
    with pytest.raises(SystemExit, match='--prefix expects <node>=<command>'):
        parse_prefixes([item])
