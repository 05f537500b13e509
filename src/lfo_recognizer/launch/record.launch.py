"""Record a robot's topics into a rosbag2 MCAP bag (for users with a full ROS 2 install).

    ros2 launch lfo_recognizer record.launch.py bag:=my_run namespace:=/robot1

Starts ``record`` (lfo_recognizer) in ``namespace``, recording scan, cmd_vel, obstacles, odom
and map (relative names, so they resolve inside the namespace). Optionally also starts the
grid-world ``sim`` and a ``strategy`` (``with_sim:=true``), as tools/make_bags.py does.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    bag = LaunchConfiguration("bag")
    namespace = LaunchConfiguration("namespace")
    with_sim = LaunchConfiguration("with_sim")
    return LaunchDescription([
        DeclareLaunchArgument("bag", default_value="",
                              description="output bag directory (default bag_<timestamp>)"),
        DeclareLaunchArgument("namespace", default_value="", description="robot namespace"),
        DeclareLaunchArgument("chunk_seconds", default_value="0.5",
                              description="write the open chunk at least this often"),
        DeclareLaunchArgument("with_sim", default_value="false",
                              description="also start roomba_sim sim + strategy"),
        DeclareLaunchArgument("map", default_value="office", description="sim map"),
        DeclareLaunchArgument("strategy", default_value="RND_WALK", description="strategy"),
        DeclareLaunchArgument("max_steps", default_value="1500", description="sim steps"),
        Node(package="lfo_recognizer", executable="record", name="record",
             namespace=namespace, output="screen",
             parameters=[{"bag": bag,
                          "chunk_seconds": LaunchConfiguration("chunk_seconds")}]),
        Node(package="roomba_sim", executable="strategy", name="strategy",
             namespace=namespace, output="screen", condition=IfCondition(with_sim),
             parameters=[{"strategy": LaunchConfiguration("strategy")}]),
        Node(package="roomba_sim", executable="sim", name="sim", namespace=namespace,
             output="screen", condition=IfCondition(with_sim),
             parameters=[{"map": LaunchConfiguration("map"),
                          "max_steps": LaunchConfiguration("max_steps"),
                          "wait_subscribers": 2}]),
    ])
