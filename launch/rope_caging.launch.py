"""Start rope_caging_node with config/params.yaml and remappable input topics.

    ros2 launch rope_caging rope_caging.launch.py cloud_topic:=/camera/depth/points
    ros2 launch rope_caging rope_caging.launch.py params_file:=/path/to/my_params.yaml
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description() -> LaunchDescription:
    default_params = os.path.join(get_package_share_directory("rope_caging"), "config",
                                  "params.yaml")
    args = [
        DeclareLaunchArgument("params_file", default_value=default_params,
                              description="ROS 2 parameter file for rope_caging_node"),
        DeclareLaunchArgument("cloud_topic", default_value="cloud",
                              description="sensor_msgs/PointCloud2 input topic"),
        DeclareLaunchArgument("mesh_topic", default_value="mesh",
                              description="rope_caging_interfaces/StampedMesh input topic"),
        DeclareLaunchArgument("mesh_plain_topic", default_value="mesh_plain",
                              description="shape_msgs/Mesh input topic (frame: mesh_frame_id)"),
        DeclareLaunchArgument("namespace", default_value="rope_caging",
                              description="namespace of the node and its relative topics "
                                          "(rope-caging replay writes under the same one)"),
        DeclareLaunchArgument("log_level", default_value="info",
                              description="logging level (debug, info, warn, error)"),
    ]
    node = Node(
        package="rope_caging",
        executable="rope_caging_node",
        name="rope_caging_node",
        namespace=LaunchConfiguration("namespace"),
        output="screen",
        emulate_tty=True,
        parameters=[LaunchConfiguration("params_file")],
        remappings=[
            ("cloud", LaunchConfiguration("cloud_topic")),
            ("mesh", LaunchConfiguration("mesh_topic")),
            ("mesh_plain", LaunchConfiguration("mesh_plain_topic")),
        ],
        arguments=["--ros-args", "--log-level", LaunchConfiguration("log_level")],
    )
    return LaunchDescription(args + [node])
