"""docs/ros_interface.md and config/<node>.yaml cannot drift: they are what rukf_ros.nodes.interface generates
from the nodes' tables, and (checked independently of the generator) the page names every topic constant, every
QoS profile, and every parameter of every node in that node's section; the config files load to the declared
defaults (test_node_parameters checks that on its own)."""
import dataclasses
import re

import yaml
from rclpy.qos import QoSProfile
from ros_helpers import REPO

from rukf_ros.motor_estimator.friction_estimator import FrictionEstimatorConfig
from rukf_ros.nodes import config_files, interface, qos, topics
from rukf_ros.settings import Setting

PAGE = REPO / 'docs' / 'ros_interface.md'


def _sections(text):
    parts = re.split(r'^## ', text, flags=re.MULTILINE)
    return {part.split('\n', 1)[0].strip(): part for part in parts[1:]}


def test_page_is_what_the_tables_generate():
    assert PAGE.read_text(encoding='utf-8') == interface.render(), \
        'docs/ros_interface.md is out of date: python -m rukf_ros.nodes.interface --write'


def test_every_topic_constant_is_an_endpoint_of_some_node_and_on_the_page():
    text = PAGE.read_text(encoding='utf-8')
    constants = {value for name, value in vars(topics).items()
                 if name.isupper() and isinstance(value, str) and value.startswith('/')}
    endpoints = {e.topic for cls in interface.NODES for e in cls.publishes() + cls.SUBSCRIBES}
    assert constants == endpoints, 'a topic in topics.py that no node table lists (or the reverse)'
    for topic in constants:
        assert f'`{topic}`' in text, topic


def test_every_qos_profile_is_on_the_page():
    text = PAGE.read_text(encoding='utf-8')
    profiles = {name for name, value in vars(qos).items() if isinstance(value, QoSProfile)}
    assert profiles == set(qos.PROFILES)
    for name in profiles:
        assert f'| `{name}` | {qos.describe(qos.PROFILES[name])} |' in text


def test_every_parameter_is_a_row_of_its_nodes_section():
    sections = _sections(PAGE.read_text(encoding='utf-8'))
    for cls in interface.NODES:
        section = sections[cls.NODE_NAME]
        for spec in cls.PARAMETERS:
            assert f'| `{spec.name}` |' in section, f'{cls.NODE_NAME}.{spec.name} is not documented'
    estimator = sections['rukf_estimator']
    for field in dataclasses.fields(FrictionEstimatorConfig):
        assert f'| `{field.name}` |' in estimator, f'FrictionEstimatorConfig.{field.name} is not documented'


def test_every_file_is_what_the_declarations_generate():
    """The config files as well as the page (python -m rukf_ros.nodes.interface --check), and the robot's
    parameter file names only declared parameters with valid values."""
    assert interface.out_of_date() == [], 'python -m rukf_ros.nodes.interface --write'


def test_a_new_declaration_reaches_the_page_and_the_config_file(monkeypatch):
    """What another change adds to a node's table needs nothing else: the next --write puts it on the page and
    into config/<node>.yaml (after the parameter declared before it, the rest of the file as written)."""
    node = interface.NODES[1]
    added = Setting('intake_queue', 64, 'samples queued before the oldest is dropped', minimum=1, maximum=4096)
    specs = node.PARAMETERS[:3] + (added,) + node.PARAMETERS[3:]
    monkeypatch.setattr(node, 'PARAMETERS', specs)
    assert '| `intake_queue` | integer | `64` | >= 1 and <= 4096 |' in interface.render()
    path = interface.CONFIG / f'{node.NODE_NAME}.yaml'
    before = path.read_text(encoding='utf-8').splitlines()
    after = interface.generated_files()[path].splitlines()
    at = after.index('    intake_queue: 64')
    assert after[at - 1].startswith(f'    {specs[2].name}:') and after[:at] + after[at + 1:] == before
    assert any('out of date' in line and f'{node.NODE_NAME}.yaml' in line for line in interface.out_of_date())


def test_every_default_is_written_as_yaml_that_loads_back_as_it():
    for node in interface.NODES:
        for spec in node.PARAMETERS:
            loaded = yaml.safe_load(config_files.yaml_value(spec.default))
            assert loaded == spec.default and type(loaded) is type(spec.default), (node.NODE_NAME, spec.name)
    for value in (1e-8, 1e300, -2.5e-07, float('inf'), "it's", '', 'true', '0.5', ['a', 'b'], [1.0, 2e-9]):
        assert yaml.safe_load(config_files.yaml_value(value)) == value, value


def test_a_parameter_file_with_an_unknown_name_or_a_bad_value_is_reported(tmp_path):
    path = tmp_path / 'robot.yaml'
    path.write_text('controller:\n  ros__parameters:\n    kp: -1.0\n    kpp: 2.0\n    use_sim_time: true\n')
    found = config_files.problems(path, 'controller', interface.NODES[2].PARAMETERS)
    assert len(found) == 2 and "'kp': must be >= 0" in found[0] and "'kpp' is not a parameter" in found[1], found
