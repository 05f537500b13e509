"""sim + strategy: ``ros2 launch roomba_sim sim.launch.py strategy:=RND_WALK map:=random``.

Arguments: namespace (''), map (random), seed (0), strategy (RND_WALK), mode (lockstep),
rate_hz (10.0), max_steps (0 = unlimited), obstacles (150).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

ARGUMENTS = {
    "namespace": ("", "namespace of the robot's topics, e.g. /robot1"),
    "map": ("random", "training-map name, 'random' or a map file path"),
    "seed": ("0", "seed of the random map and of the strategy"),
    "strategy": ("RND_WALK", "WALK, RND_WALK, CRASH, RND_CRASH, ZIGZAG or RND_ZIGZAG"),
    "mode": ("lockstep", "lockstep or rate"),
    "rate_hz": ("10.0", "steps per second in rate mode"),
    "max_steps": ("0", "stop the sim after this many steps (0 = unlimited)"),
    "obstacles": ("150", "obstacles of a random map"),
}


def generate_launch_description():
    arg = LaunchConfiguration
    return LaunchDescription([
        *(DeclareLaunchArgument(name, default_value=default, description=text)
          for name, (default, text) in ARGUMENTS.items()),
        Node(package="roomba_sim", executable="strategy", name="strategy",
             namespace=arg("namespace"), output="screen",
             parameters=[{"strategy": arg("strategy"), "seed": arg("seed")}]),
        Node(package="roomba_sim", executable="sim", name="sim", namespace=arg("namespace"),
             output="screen",
             parameters=[{"map": arg("map"), "seed": arg("seed"), "mode": arg("mode"),
                          "rate_hz": arg("rate_hz"), "max_steps": arg("max_steps"),
                          "obstacles": arg("obstacles"), "wait_subscribers": 1}]),
    ])
