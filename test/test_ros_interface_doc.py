"""docs/ros_interface.md cannot drift: it is what rukf_ros.nodes.interface generates from the nodes'
tables, and (checked independently of the generator) it names every topic constant, every QoS
profile, and every parameter of every node in that node's section."""
import dataclasses
import re

from rclpy.qos import QoSProfile

from ros_helpers import REPO
from rukf_ros.motor_estimator.friction_estimator import FrictionEstimatorConfig
from rukf_ros.nodes import interface, qos, topics

PAGE = REPO / 'docs' / 'ros_interface.md'


def _sections(text):
    parts = re.split(r'^## ', text, flags=re.MULTILINE)
    return {part.split('\n', 1)[0].strip(): part for part in parts[1:]}


def test_page_is_what_the_tables_generate():
    assert PAGE.read_text(encoding='utf-8') == interface.render(), \
        'docs/ros_interface.md is out of date: python -m rukf_ros.nodes.interface docs/ros_interface.md'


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
