"""docs/ros_interface.md and config/<node>.yaml, generated from the nodes' own tables: their topics
(``PUBLISHES`` / ``SUBSCRIBES``, :mod:`rukf_ros.nodes.topics`), QoS (:mod:`rukf_ros.nodes.qos`) and
parameters (``PARAMETERS``: :class:`rukf_ros.settings.Setting` declarations; the estimator's
come from FrictionEstimatorConfig's and InputRuleSettings' fields, the controller's and motor_sim's
largely from those of the control and dynamics types). A parameter declared anywhere in a node's table
appears on the page and in its config file with the next ``--write``.

    python -m rukf_ros.nodes.interface --write    # rewrite docs/ros_interface.md and config/<node>.yaml
    python -m rukf_ros.nodes.interface --check    # exit 1 naming each file that is out of date
    python -m rukf_ros.nodes.interface            # print the page

Tests compare the page and the config files with what this generates, so a parameter or topic added
without regenerating them fails the suite.
"""
import math
import re
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path

from rukf_ros.control.law import MODEL_INERTIA, MODEL_OMEGA_S, ControllerGains
from rukf_ros.control.reference import PaperReference
from rukf_ros.control.supervisor import (
    JUMP_CONFIRMATIONS,
    JUMP_THRESHOLD,
    MAX_ESTIMATE_AGE,
    WATCHDOG_LOG_PERIOD,
    Plausibility,
    WatchdogTimeouts,
)
from rukf_ros.dynamics.drive import BRAKE_DAMPING
from rukf_ros.dynamics.encoder import COUNTS_PER_REV
from rukf_ros.dynamics.motor import PLANT_SUBSTEP, MotorParameters
from rukf_ros.motor_estimator.input_rules import InputRuleSettings
from rukf_ros.motor_estimator.publish_gate import MAX_PUBLISH_AGE
from rukf_ros.nodes import config_files, qos
from rukf_ros.nodes.controller import ControllerNode
from rukf_ros.nodes.motor_sim import MotorSimNode
from rukf_ros.nodes.parameters import IGNORED_PREFIXES, POSITIVE_FLOOR, ParameterSpec
from rukf_ros.nodes.recorder import Recorder
from rukf_ros.nodes.rukf_estimator import CONFIG_PARAMETERS, EstimatorNode
from rukf_ros.nodes.topics import Endpoint
from rukf_ros.settings import declarations, described_field

#: The nodes of the package, in the order of the graph.
NODES = (MotorSimNode, EstimatorNode, ControllerNode, Recorder)

PURPOSE = {
    'motor_sim': 'The simulated DC motor with Stribeck friction, its encoder and (optionally) the clock',
    'rukf_estimator': 'The UKF/RUKF estimator of angle, velocity and friction parameters',
    'controller': 'PD + feed-forward + friction compensation on the estimate, with a watchdog',
    'recorder': 'Records topics of the running graph into a rosbag2 MCAP bag',
}


def _fields(cls) -> str:
    """The declared fields of ``cls`` listed for a note (read from the class: a new field shows up by itself)."""
    names = [f'`{spec.name}`' for spec in declarations(cls)]
    return names[0] if len(names) == 1 else ', '.join(names[:-1]) + ' and ' + names[-1]


#: Where the parameters the nodes take from the core are declared (the node restates none of them).
CORE_DECLARED = {
    'motor_sim': f'{_fields(MotorParameters)} are the fields of `MotorParameters` (rukf_ros/dynamics/motor.py), '
                 'the simulated plant\'s truth, declared there once: the offline experiment\'s plant is held '
                 f'to the same ranges; `{PLANT_SUBSTEP.name}`, `{COUNTS_PER_REV.name}` and `{BRAKE_DAMPING.name}` '
                 'are declared beside `MotorPlant`, `Encoder` and `CommandHold` (rukf_ros/dynamics/), which check '
                 'them.',
    'controller': f'{_fields(ControllerGains)} are the fields of `ControllerGains`, `{MODEL_INERTIA.name}` and '
                  f'`{MODEL_OMEGA_S.name}` the compensation model of `FrictionCompensatingPD` '
                  '(rukf_ros/control/law.py), '
                  f'{_fields(PaperReference)} the fields of `PaperReference` (rukf_ros/control/reference.py), '
                  f'{_fields(WatchdogTimeouts)} those of `WatchdogTimeouts`, {_fields(Plausibility)} those of '
                  f'`Plausibility`, `{JUMP_THRESHOLD.name}` and `{JUMP_CONFIRMATIONS.name}` the arguments of '
                  f'`StampTimeline`, `{MAX_ESTIMATE_AGE.name}` that of `EstimateAge` and `{WATCHDOG_LOG_PERIOD.name}` '
                  'that of `ThrottledLog` (rukf_ros/control/supervisor.py), declared there once (the offline '
                  'experiment\'s gains and reference are held to the same ranges); the rules between them, '
                  '`zero_torque_timeout >= stale_timeout` and `alpha_min <= alpha_max` element by element, are '
                  'checked there too.',
}

NOTES = {
    'rukf_estimator': [f'The parameters from `{CONFIG_PARAMETERS[0].name}` to `{CONFIG_PARAMETERS[-1].name}` '
                       'are the fields of '
                       '`FrictionEstimatorConfig` (rukf_ros/motor_estimator/friction_estimator.py), '
                       'generated from them: the same names, defaults, ranges and descriptions as in '
                       'the offline experiment and `rukf-bag replay`. Runtime changes of the noise '
                       'levels rebuild the filter at the current estimate. '
                       + ', '.join(f'`{spec.name}`' for spec in declarations(InputRuleSettings)
                                   if described_field(InputRuleSettings, spec.name))
                       + ' are the declared fields of `InputRuleSettings` (rukf_ros/motor_estimator/input_rules.py), '
                       'the input rules `rukf-bag replay` runs too; '
                       f'`{MAX_PUBLISH_AGE.name}` is the publish gate\'s (rukf_ros/motor_estimator/publish_gate.py: '
                       'the controller\'s estimate-age rule and range).',
                       'On a robot (config/rukf_estimator_robot.yaml): `input_qos: best_effort` matches a '
                       'BEST_EFFORT /joint_states; `input_period` 0 learns the stream\'s interval for '
                       '`samples_missed` and `input_rate_hz`; with `torque_source: auto` an empty or NaN effort '
                       'means "not reported" (the command topic is used); an estimate made without any known '
                       'torque publishes the state but no friction parameters (WARN `no torque for joint ...`, '
                       '`torque_unknown`, `friction_withheld`); a stream refused as a whole gives one throttled '
                       'WARN and an ERROR naming topic, joint, field and the parameter to change; '
                       '`continuous_joint` unwraps a joint wrapping at +-pi. With `estimate_omega_s` '
                       '`/rukf/friction_parameters` also carries `omega_s` and `omega_s_std` (names 6 and 7); '
                       'on a joint moving faster than 3x the first-guess `omega_s` at start the estimation of '
                       'omega_s is refused for the run (WARN `estimate_omega_s refused: ...`, `omega_s_estimated` '
                       'false, omega_s fixed at the guess, std 0). With `estimate_omega_s` the alphas are kept >= 0, '
                       'and an estimate held at a bound of omega_s is challenged by a second estimator restarted off '
                       'it (`omega_s_escape_trial`; `omega_s_escape_trials` and `omega_s_escapes` on /diagnostics '
                       'count the trials and the takeovers).'],
    'motor_sim': [CORE_DECLARED['motor_sim']],
    'controller': [CORE_DECLARED['controller'],
                   '/diagnostics judge the estimate stream since the previous report, before the watchdog '
                   'mode: `no estimate yet on <topic>` (WARN), `estimator silent: ...` after 1 s of wall time '
                   'without one (ERROR; simulated time stands still when the estimator is gone), `estimates '
                   'stale on arrival` (ERROR: older than max_estimate_age on the node clock, e.g. use_sim_time '
                   'differs), `every estimate refused ...` with the reasons (ERROR), `<n> duplicate_stamp and '
                   '<m> out_of_order estimates dropped ...` with the publisher count (WARN).'],
    'recorder': ['Subscribes (serialized, nothing is deserialised) to each topic of `topics` once a '
                 'publisher shows up, with the QoS the publishers offer (RELIABLE only if every '
                 'publisher is, TRANSIENT_LOCAL only if every publisher is; KEEP_LAST `queue_depth`), '
                 'as rosbag2 does. Publishes nothing of its own. With `use_sim_time` the receive '
                 'times are the newest recorded `/clock`.'],
}

INTRO = f"""# ROS interface

Generated by `python -m rukf_ros.nodes.interface --write` (with config/<node>.yaml) from the nodes'
parameter declarations and topic constants; the suite fails when this page or a config file and the code
disagree (`--check` says which).

Run a node with `ros2 run rukf_ros <node> --ros-args --params-file config/<node>.yaml`; the files in
config/ hold every parameter with its default. Topic names are the defaults in the root namespace:
motor_sim, rukf_estimator and controller create them relative (`motor/encoder`), so `-r __ns:=/robot2`
moves a node's topics to `/robot2/...` (two estimator-controller pairs in two namespaces do not mix) and
`-r /motor/encoder:=/joint_states` remaps as usual; `/clock` and `/diagnostics` stay global, each status
named `rukf_ros: <fully qualified node name>`. The recorder records the names it is given. Drop counts
and /diagnostics name the estimator's inputs as resolved (`dropped /joint_states:empty`).

## Conventions

* **Parameters are checked at start-up.** A value outside its range, of the wrong type, a parameter
  the node does not have (a misspelling: the message names the closest known one), a missing or
  malformed `--params-file`, or a `-p` value rcl cannot parse ends the node with one line on stderr
  and exit code 2. rclpy's own parameters (`use_sim_time`, `start_type_description_service`) are
  accepted; `{"*, ".join(IGNORED_PREFIXES)}*` is honoured the rclpy way by rukf_estimator's input
  subscriptions (`qos_overrides.<topic as remapped>.subscription.reliability`, `.history`, `.depth`) and
  otherwise accepted and ignored with a warning (the other nodes fix their QoS, below). So a
  parameter file whose `/**:` section applies to every node may give each node only parameters it has.
* **Read-only** parameters are fixed at start-up; the others (marked *runtime*) can be changed with
  `ros2 param set`, which refuses an invalid value with a reason naming the parameter.
* **Ranges are inclusive**, as ROS's `FloatingPointRange` is. A strictly positive float ("> 0") has
  the range [{POSITIVE_FLOOR!r}, max]: {POSITIVE_FLOOR!r} is the smallest positive double, so "at least
  {POSITIVE_FLOOR!r}" is exactly "greater than 0"; the descriptor's constraint text says `> 0`. A
  missing end is `-inf`/`inf`.
* **An integer is accepted where a float is meant** (`-p J:=1`, `-p alpha:=[1,0,0]`,
  `ros2 param set /motor_sim max_torque 20`): it is converted before rclpy checks the type, and the
  parameter stays a double.
* **Empty lists** are string arrays holding `[]`, so `ros2 param get/dump` show them; every node's
  `ros2 param dump` loads back with `--params-file` and gives the same dump.
* **Start-up line**: each node logs one INFO line saying what it runs, on which topics and clock.
* **Clock**: motor_sim drives `/clock` (`publish_clock`) and stamps everything, `/diagnostics`
  included, with the simulated time it publishes; the other nodes run on their node clock
  (`use_sim_time:=true` in the closed loop: they subscribe to `/clock` with rclpy's time source,
  BEST_EFFORT depth 1). `/diagnostics` is published every `diagnostics_period` seconds of wall time,
  so a node keeps reporting while simulated time stands still.
"""


def _number(value) -> str:
    if isinstance(value, int):
        return str(value)
    if math.isinf(value):
        return '-inf' if value < 0 else 'inf'
    return f'{value:g}'


def _range(spec: ParameterSpec) -> str:
    if spec.choices:
        return 'one of ' + ', '.join(f'`{c}`' for c in spec.choices)
    low = spec.minimum
    parts = []
    if spec.positive and (low is None or low <= 0):
        parts.append('> 0')
    elif low is not None:
        parts.append(f'>= {_number(low)}')
    if spec.maximum is not None:
        parts.append(f'<= {_number(spec.maximum)}')
    text = ' and '.join(parts)
    if spec.length is not None:
        text = f'{spec.length} values' + (f', each {text}' if text else '')
    return text


def _value(value) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, str):
        return f"'{value}'"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_value(v) for v in value) + ']'
    return str(value)


def _type(spec: ParameterSpec) -> str:
    default = spec.default
    if isinstance(default, (list, tuple)):
        if not default or isinstance(default[0], str):
            return 'string[]'
        return 'double[]' if isinstance(default[0], float) else 'integer[]'
    return {bool: 'bool', int: 'integer', float: 'double', str: 'string'}[type(default)]


def _cell(text: str) -> str:
    """Table-cell text: ``|`` escaped, ``<placeholders>`` kept visible (not taken for HTML)."""
    return re.sub(r'<([^<>\s]+)>', r'&lt;\1&gt;', text.replace('|', '\\|'))


def parameter_table(specs: Iterable[ParameterSpec]) -> list[str]:
    lines = ['| parameter | type | default | range | runtime | description |',
             '|---|---|---|---|---|---|']
    for spec in specs:
        lines.append(f'| `{spec.name}` | {_type(spec)} | `{_value(spec.default)}` | {_cell(_range(spec))} '
                     f'| {"yes" if spec.runtime else ""} | {_cell(spec.text)} |')
    return lines


def topic_table(endpoints: Sequence[Endpoint]) -> list[str]:
    lines = ['| topic | type | QoS | when | content |', '|---|---|---|---|---|']
    for e in endpoints:
        lines.append(f'| `{e.topic}` | `{e.type}` | {qos.describe(qos.PROFILES[e.qos])} '
                     f'| {_cell(e.when) or "always"} | {_cell(e.content)} |')
    return lines


def node_section(node_class) -> list[str]:
    name = node_class.NODE_NAME
    lines = [f'## {name}', '', f'{PURPOSE[name]}. `ros2 run rukf_ros {name}`, module '
             f'`{node_class.__module__}`.', '']
    publishes, subscribes = node_class.publishes(), node_class.SUBSCRIBES
    if publishes:
        lines += ['Publishes:', ''] + topic_table(publishes) + ['']
    if subscribes:
        lines += ['Subscribes:', ''] + topic_table(subscribes) + ['']
    for note in NOTES.get(name, ()):
        lines += [note, '']
    lines += ['Parameters:', ''] + parameter_table(node_class.PARAMETERS) + ['']
    return lines


def qos_section() -> list[str]:
    lines = ['## QoS profiles', '', '| profile | policies |', '|---|---|']
    for name, profile in qos.PROFILES.items():
        lines.append(f'| `{name}` | {qos.describe(profile)} |')
    paragraphs = (qos.__doc__ or '').strip().split('\n\n')[1:]   # why these profiles
    for paragraph in paragraphs:
        lines += ['', ' '.join(line.strip() for line in paragraph.splitlines())]
    return lines + ['']


def render() -> str:
    lines = [INTRO]
    for node_class in NODES:
        lines += node_section(node_class)
    lines += qos_section()
    return '\n'.join(lines).rstrip() + '\n'


REPO = Path(__file__).resolve().parents[2]
PAGE = REPO / 'docs' / 'ros_interface.md'
CONFIG = REPO / 'config'
#: Parameter files that are not the defaults (checked: known parameters, valid values; not generated).
OTHER_CONFIGS = {'rukf_estimator_robot.yaml': 'rukf_estimator'}


def generated_files() -> dict[Path, str]:
    """Every generated file with the text it should hold: the page and each node's config/<node>.yaml."""
    files = {PAGE: render()}
    for node_class in NODES:
        path = CONFIG / f'{node_class.NODE_NAME}.yaml'
        existing = path.read_text(encoding='utf-8') if path.exists() else ''
        files[path] = config_files.render(node_class.NODE_NAME, node_class.PARAMETERS, existing)
    return files


def out_of_date() -> list[str]:
    """One line per generated file that differs from what the code generates, and per problem of the
    other parameter files; empty when everything agrees."""
    found = [f'{path.relative_to(REPO)} is out of date' for path, text in generated_files().items()
             if not path.exists() or path.read_text(encoding='utf-8') != text]
    parameters = {node_class.NODE_NAME: node_class.PARAMETERS for node_class in NODES}
    for name, node_name in OTHER_CONFIGS.items():
        found += config_files.problems(CONFIG / name, node_name, parameters[node_name])
    return found


def main(argv: Sequence[str] = ()) -> int:
    argv = list(argv)
    if argv == ['--write']:
        for path, text in generated_files().items():
            path.write_text(text, encoding='utf-8')
        return 0
    if argv == ['--check']:
        found = out_of_date()
        for line in found:
            print(f'{line} (python -m rukf_ros.nodes.interface --write)', file=sys.stderr)
        return 1 if found else 0
    text = render()
    if argv:
        Path(argv[0]).write_text(text, encoding='utf-8')
    else:
        sys.stdout.write(text)
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
