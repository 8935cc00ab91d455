"""The closed loop of the main job for ``ros2 launch``: motor_sim, rukf_estimator, controller and (optionally)
the recorder, each with its installed config file (share/rukf_ros/config) and the parameters
``rukf-closed-loop`` sets on top of it (:func:`rukf_ros.runner.orchestration.node_parameters`, one source
for both). Without the runner's monitor and summary: stop it with Ctrl-C. The run ends when any of its nodes
exits -- motor_sim after ``duration``, or a node that died: every process exit shuts the launch down (the
others get SIGINT, so the recorder closes its bag), instead of leaving the rest running.

    ros2 launch rukf_ros closed_loop.launch.py
    ros2 launch rukf_ros closed_loop.launch.py estimator:=ukf record:=false
    ros2 launch rukf_ros closed_loop.launch.py real_time_factor:=0.0 duration:=60.0 output:=bags/run1

The launch arguments are described in docs/launch.md.
"""
from launch.actions import DeclareLaunchArgument, OpaqueFunction, RegisterEventHandler, Shutdown
from launch.event_handlers import OnProcessExit
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

from launch import LaunchDescription
from rukf_ros.runner.orchestration import node_parameters

PACKAGE = 'rukf_ros'
#: Wall seconds motor_sim waits for the other nodes to be matched before its first sample.
STARTUP_TIMEOUT = 60.0

#: The spellings of a boolean launch argument (ROS users write both cases).
BOOLEAN = ('true', 'True', 'false', 'False')

#: (name, default, description, choices or None)
ARGUMENTS = (
    ('estimator', 'irukf', 'filter of rukf_estimator', ('irukf', 'rukf', 'ukf')),
    ('horizon', '4', 'RUKF horizon in samples (rukf_estimator horizon, an integer >= 1)', None),
    ('use_sim_time', 'true', 'true: motor_sim publishes /clock and every node runs on simulated time; '
                             'false: wall-clock stamps (needs real_time_factor 1.0)', BOOLEAN),
    ('record', 'true', 'start the recorder', BOOLEAN),
    ('output', '', "the recorder's bag folder; empty: rukf_bag_<date>_<time> in the working directory", None),
    ('real_time_factor', '1.0', 'motor_sim pacing: 1.0 real time; 0.0 lock-step, as fast as the graph answers',
     None),
    ('duration', '0.0', 'simulated seconds after which motor_sim stops; 0.0: until stopped', None),
)


def _flag(name: str, text: str) -> bool:
    value = text.strip().lower()
    if value in ('true', '1'):
        return True
    if value in ('false', '0'):
        return False
    raise ValueError(f"launch argument {name}:={text!r}: expected true or false")


def _number(name: str, text: str, minimum: float, integer: bool = False):
    """``text`` as a number >= ``minimum``; a ValueError naming the argument otherwise."""
    kind = 'an integer' if integer else 'a number'
    try:
        value = int(text) if integer else float(text)
    except ValueError:
        raise ValueError(f'launch argument {name}:={text!r}: expected {kind} >= {minimum:g}') from None
    if not value >= minimum or value == float('inf'):
        raise ValueError(f'launch argument {name}:={text!r}: expected {kind} >= {minimum:g}')
    return value


def _nodes(context):
    """The nodes, in the runner's start order, once the launch arguments are known."""
    value = {name: LaunchConfiguration(name).perform(context) for name, *_ in ARGUMENTS}
    sim_time = _flag('use_sim_time', value['use_sim_time'])
    record = _flag('record', value['record'])
    real_time_factor = _number('real_time_factor', value['real_time_factor'], 0.0)
    duration = _number('duration', value['duration'], 0.0)
    horizon = _number('horizon', value['horizon'], 1, integer=True)
    estimators = next(choices for name, _, _, choices in ARGUMENTS if name == 'estimator')
    if value['estimator'] not in estimators:
        raise ValueError(f"launch argument estimator:={value['estimator']!r}: expected one of {', '.join(estimators)}")
    if not sim_time and real_time_factor != 1.0:
        raise ValueError('use_sim_time:=false needs real_time_factor:=1.0 (stamps must keep pace with the '
                         'wall clock)')
    graph = node_parameters(record=record, sim_time=sim_time, real_time_factor=real_time_factor,
                            duration=duration, startup_timeout=STARTUP_TIMEOUT, estimator=value['estimator'],
                            horizon=horizon, bag_dir=value['output'], monitor=False)
    nodes = [Node(package=PACKAGE, executable=name, name=name, output='screen',
                  parameters=[PathJoinSubstitution([FindPackageShare(PACKAGE), 'config', f'{name}.yaml']),
                              parameters])
             for name, parameters in graph.items()]
    # Any node's exit ends the run: motor_sim's after `duration`, or one that died (then the rest would wait
    # forever). Shutdown sends the others SIGINT: each prints its stats and the recorder closes its bag.
    ends = [RegisterEventHandler(OnProcessExit(target_action=node, on_exit=[Shutdown(
        reason=f'{name} exited: the closed loop ends')])) for node, name in zip(nodes, graph)]
    return nodes + ends


def generate_launch_description():
    declared = [DeclareLaunchArgument(name, default_value=default, description=description,
                                      **({'choices': list(choices)} if choices else {}))
                for name, default, description, choices in ARGUMENTS]
    return LaunchDescription([*declared, OpaqueFunction(function=_nodes)])
