"""Test-suite wide set-up.

DDS isolation happens here, before any test imports rclpy: every pytest run gets a ROS domain of its
own (derived from the process id unless RUKF_TEST_DOMAIN_ID is set) and discovery stays on localhost,
so concurrent runs on one machine never see each other's topics.
"""
import os
import tempfile

os.environ['ROS_DOMAIN_ID'] = os.environ.get('RUKF_TEST_DOMAIN_ID', str(1 + os.getpid() % 100))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
os.environ.setdefault('ROS_LOG_DIR', tempfile.mkdtemp(prefix='rukf_test_roslog_'))
os.environ.setdefault('MPLBACKEND', 'Agg')
