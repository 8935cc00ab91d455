"""The closed loop of the main job for ``ros2 launch``: motor_sim, rukf_estimator, controller and (optionally)
the recorder, each with its installed config file (share/rukf_ros/config) and the parameters
``rukf-closed-loop`` sets on top of it (:func:`rukf_ros.runner.orchestration.node_parameters`, one source
for both). Without the runner's monitor and summary: stop it with Ctrl-C.

    ros2 launch rukf_ros closed_loop.launch.py
    ros2 launch rukf_ros closed_loop.launch.py estimator:=ukf record:=false
    ros2 launch rukf_ros closed_loop.launch.py real_time_factor:=0.0 duration:=60.0 output:=bags/run1

The launch arguments are described in docs/launch.md.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

from rukf_ros.runner.orchestration import node_parameters

PACKAGE = 'rukf_ros'
#: Wall seconds motor_sim waits for the other nodes to be matched before its first sample.
STARTUP_TIMEOUT = 60.0

#: (name, default, description, choices or None)
ARGUMENTS = (
    ('estimator', 'irukf', 'filter of rukf_estimator', ('irukf', 'rukf', 'ukf')),
    ('horizon', '4', 'RUKF horizon in samples (rukf_estimator horizon)', None),
    ('use_sim_time', 'true', 'true: motor_sim publishes /clock and every node runs on simulated time; '
                             'false: wall-clock stamps (needs real_time_factor 1.0)', ('true', 'false')),
    ('record', 'true', 'start the recorder', ('true', 'false')),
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
    raise ValueError(f"launch argument {name}:={text!r}: expected 'true' or 'false'")


def _nodes(context):
    """The nodes, in the runner's start order, once the launch arguments are known."""
    value = {name: LaunchConfiguration(name).perform(context) for name, *_ in ARGUMENTS}
    sim_time = _flag('use_sim_time', value['use_sim_time'])
    real_time_factor = float(value['real_time_factor'])
    if not sim_time and real_time_factor != 1.0:
        raise ValueError('use_sim_time:=false needs real_time_factor:=1.0 (stamps must keep pace with the '
                         'wall clock)')
    graph = node_parameters(record=_flag('record', value['record']), sim_time=sim_time,
                            real_time_factor=real_time_factor, duration=float(value['duration']),
                            startup_timeout=STARTUP_TIMEOUT, estimator=value['estimator'],
                            horizon=int(value['horizon']), bag_dir=value['output'], monitor=False)
    return [Node(package=PACKAGE, executable=name, name=name, output='screen',
                 parameters=[PathJoinSubstitution([FindPackageShare(PACKAGE), 'config', f'{name}.yaml']),
                             parameters])
            for name, parameters in graph.items()]


def generate_launch_description():
    declared = [DeclareLaunchArgument(name, default_value=default, description=description,
                                      **({'choices': list(choices)} if choices else {}))
                for name, default, description, choices in ARGUMENTS]
    return LaunchDescription([*declared, OpaqueFunction(function=_nodes)])
