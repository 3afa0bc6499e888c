"""ROS 2 launch file for users with a full ROS 2 Jazzy install (``ros2 launch copad_launch
copad.launch.py``). Same nodes and parameters as ``copad-launch``.

NOTE: ``launch``/``launch_ros`` are not on PyPI, so this file is NOT exercised by the project's
tests (only compiled); ``copad-launch`` is the tested launcher.

Arguments: params_file (default: the packages' own YAML files), namespace, use_sim_time.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    fusion_yaml = os.path.join(get_package_share_directory('copad_fusion'), 'config', 'fusion.yaml')
    predictor_yaml = os.path.join(get_package_share_directory('copad_predictor'), 'config',
                                  'predictor.yaml')
    namespace = LaunchConfiguration('namespace')
    use_sim_time = LaunchConfiguration('use_sim_time')
    params_file = LaunchConfiguration('params_file')
    return LaunchDescription([
        DeclareLaunchArgument('namespace', default_value=''),
        DeclareLaunchArgument('use_sim_time', default_value='false'),
        DeclareLaunchArgument('params_file', default_value=fusion_yaml,
                              description='extra parameters file applied after the defaults'),
        Node(package='copad_fusion', executable='copad-fusion-node', name='copad_fusion',
             namespace=namespace, output='screen',
             parameters=[fusion_yaml, params_file, {'use_sim_time': use_sim_time}]),
        Node(package='copad_predictor', executable='copad-predictor-node', name='copad_predictor',
             namespace=namespace, output='screen',
             parameters=[predictor_yaml, params_file, {'use_sim_time': use_sim_time}]),
    ])
