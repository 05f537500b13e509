"""The live demo: sim + strategy + recognize.

``ros2 launch lfo_recognizer demo.launch.py models:=models/ strategy:=RND_CRASH``

Arguments: models (the directory ``train --out`` wrote, or comma-separated files; required),
method (context), model (1: the PFAs' memory model with method:=pfa), namespace (''),
map (random), seed (0), strategy (RND_WALK), score (policy), window (100),
max_steps (1500; 0 = unlimited). The strategy is not told to the recognizer.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

ARGUMENTS = {
    "models": (None, "directory of model files (train --out), or comma-separated files"),
    "method": ("context", "context (adaptive context model) or pfa"),
    "model": ("1", "method pfa: memory model N, the *.model{N}.json files of the directory"),
    "namespace": ("", "namespace of the robot's topics, e.g. /robot1"),
    "map": ("random", "training-map name, 'random' or a map file path"),
    "seed": ("0", "seed of the random map and of the strategy"),
    "strategy": ("RND_WALK", "WALK, RND_WALK, CRASH, RND_CRASH, ZIGZAG or RND_ZIGZAG"),
    "score": ("policy", "joint (Eq. 5) or policy"),
    "window": ("100", "steps of the sliding-window risk"),
    "max_steps": ("1500", "stop the sim after this many steps (0 = unlimited)"),
}


def generate_launch_description():
    arg = LaunchConfiguration
    declared = [DeclareLaunchArgument(name, description=text) if default is None else
                DeclareLaunchArgument(name, default_value=default, description=text)
                for name, (default, text) in ARGUMENTS.items()]
    return LaunchDescription([
        *declared,
        Node(package="lfo_recognizer", executable="recognize", name="recognize",
             namespace=arg("namespace"), output="screen",
             parameters=[{"models": arg("models"), "method": arg("method"),
                          "model": ParameterValue(arg("model"), value_type=int),
                          "score": arg("score"), "window": arg("window")}]),
        Node(package="roomba_sim", executable="strategy", name="strategy",
             namespace=arg("namespace"), output="screen",
             parameters=[{"strategy": arg("strategy"), "seed": arg("seed"),
                          "wait_subscribers": 2}]),
        Node(package="roomba_sim", executable="sim", name="sim", namespace=arg("namespace"),
             output="screen",
             parameters=[{"map": arg("map"), "seed": arg("seed"),
                          "max_steps": arg("max_steps"), "wait_subscribers": 2}]),
    ])
