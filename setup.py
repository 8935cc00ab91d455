"""ament_python build script for rukf_ros.

``colcon build`` installs the console scripts into ``lib/rukf_ros`` (see setup.cfg) so that
``ros2 run rukf_ros <node>`` finds them; ``pip install`` puts the same scripts into ``bin/``. The config files
and ``launch/closed_loop.launch.py`` go to ``share/rukf_ros`` (``ros2 launch rukf_ros closed_loop.launch.py``).
"""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'rukf_ros'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*', 'benchmarks', 'benchmarks.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', glob('config/*.yaml') + glob('config/*.xml')),
        ('share/' + PACKAGE + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools', 'numpy', 'scipy', 'numba'],
    zip_safe=True,
    maintainer='rukf_ros maintainers',
    maintainer_email='maintainers@rukf-ros.dev',
    description='Receding-horizon unscented Kalman filter for discontinuous dynamics, on ROS 2',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            # ROS nodes: `ros2 run rukf_ros <name>`
            'motor_sim = rukf_ros.nodes.motor_sim:main',
            'rukf_estimator = rukf_ros.nodes.rukf_estimator:main',
            'controller = rukf_ros.nodes.controller:main',
            'recorder = rukf_ros.nodes.recorder:main',
            'estimation_container = rukf_ros.nodes.container:main',
            'closed_loop_container = rukf_ros.nodes.container:closed_loop_main',
            'fused_loop = rukf_ros.nodes.fused_loop:main',
            # Tools
            'rukf-closed-loop = rukf_ros.runner.closed_loop:main',
            'rukf-experiment = rukf_ros.experiment.cli:main',
            'rukf-chattering = rukf_ros.experiment.chattering:main',
            'rukf-bag = rukf_ros.bag_tools.cli:main',
        ],
    },
)
