"""One reading of the estimator's settings everywhere: the node's parameters, config/rukf_estimator.yaml
read by `rukf-bag replay`, and FrictionEstimatorConfig's defaults give the same configuration
(measurement_variance 0 read as None once, from the field's metadata)."""
from ros_helpers import CONFIG
from rukf_ros.bag_tools.replay import load_estimator_config
from rukf_ros.motor_estimator.friction_estimator import FrictionEstimatorConfig
from rukf_ros.motor_estimator.settings import read_none, to_parameters
from rukf_ros.nodes.rukf_estimator import PARAMETERS, estimator_config


def test_replay_and_node_read_the_config_file_as_the_defaults():
    node_defaults = estimator_config({spec.name: spec.default for spec in PARAMETERS})
    assert node_defaults == FrictionEstimatorConfig()
    assert load_estimator_config(CONFIG / 'rukf_estimator.yaml') == FrictionEstimatorConfig()
    assert FrictionEstimatorConfig().measurement_variance is None


def test_none_is_written_as_the_metadata_value_and_read_back():
    written = to_parameters(FrictionEstimatorConfig())
    assert written['measurement_variance'] == 0.0
    assert read_none(FrictionEstimatorConfig, {'measurement_variance': 0.0, 'other': 0.0}) == \
        {'measurement_variance': None, 'other': 0.0}
    assert read_none(FrictionEstimatorConfig, {'measurement_variance': 1e-7}) == {'measurement_variance': 1e-7}
