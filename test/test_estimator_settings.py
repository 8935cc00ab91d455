"""One reading of the estimator's settings everywhere: the node's parameters, config/rukf_estimator.yaml
read by `rukf-bag replay`, and FrictionEstimatorConfig's defaults give the same configuration
(measurement_variance 0 read as None once, from the field's metadata)."""
from ros_helpers import CONFIG

from rukf_ros.bag_tools.replay import load_estimator_config
from rukf_ros.motor_estimator.friction_estimator import FrictionEstimatorConfig
from rukf_ros.nodes.rukf_estimator import PARAMETERS, estimator_config
from rukf_ros.settings import read_none, to_parameters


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


def test_the_config_is_validated_by_its_declarations():
    """One range per field: the value just past each numeric field's declared end is refused by the
    dataclass itself, naming the field, and each declared end is accepted (the offline experiment and
    `rukf-bag replay` accept no more than the node does)."""
    import pytest

    from rukf_ros.settings import settings
    checked = 0
    for name, default, spec in settings(FrictionEstimatorConfig):
        if not isinstance(default, (int, float)) or isinstance(default, bool) or spec.maximum is None:
            continue
        if name in ('omega_s_min', 'omega_s_max', 'omega_s'):
            continue          # tied to each other by the cross-field rules
        beyond = spec.maximum + 1 if isinstance(default, int) else spec.maximum * 2
        with pytest.raises(ValueError, match=f'^{name}: must be'):
            FrictionEstimatorConfig(**{name: beyond})
        FrictionEstimatorConfig(**{name: spec.maximum})
        checked += 1
    assert checked >= 15


def test_the_input_rule_parameters_are_declared_once():
    """time_jump_threshold, max_gap and input_period: the node's parameters are the input rules' own field
    declarations (default, range, description), and the bag tools and the controller start from the same
    defaults; a value the node refuses is refused by the rules too."""
    import dataclasses

    import pytest

    from rukf_ros.bag_tools.estimator_run import ReplaySettings
    from rukf_ros.bag_tools.play import PlaySettings
    from rukf_ros.motor_estimator.input_rules import InputRuleSettings
    from rukf_ros.nodes.controller import PARAMETERS as CONTROLLER_PARAMETERS
    node = {spec.name: spec for spec in PARAMETERS}
    fields = {f.name: f for f in dataclasses.fields(InputRuleSettings)}
    for name in ('time_jump_threshold', 'max_gap', 'input_period'):
        declared = fields[name].metadata['setting']
        assert (node[name].default, node[name].minimum, node[name].maximum, node[name].description) == \
            (getattr(InputRuleSettings(), name), declared.minimum, declared.maximum, declared.description), name
    defaults = InputRuleSettings()
    for settings in (ReplaySettings(), PlaySettings()):
        assert (settings.time_jump_threshold, settings.max_gap) == (defaults.time_jump_threshold, defaults.max_gap)
    controller = {spec.name: spec for spec in CONTROLLER_PARAMETERS}
    assert controller['time_jump_threshold'].default == defaults.time_jump_threshold
    assert node['max_gap'].check(0.005) is not None
    with pytest.raises(ValueError, match='^max_gap: must be'):
        InputRuleSettings(max_gap=0.005)
