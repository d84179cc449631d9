"""Start the mountsim node from ROS 2: `ros2 launch launch_configs/mount_sim.launch.py`.

mountsim is a standalone binary (pure Rust, ros2-client over RustDDS), not a ROS package, so the launch
file starts it as a process. Arguments (all optional):

  config:=b0            a launch config file or built-in model name (a0 a1 b0 b1 b2 c0 c1)
  params:=<file>        parameters YAML (default: mount_sim_params.yaml beside this file)
  record:=<dir>         record what is published as a rosbag2 bag
  mountsim:=mountsim    the binary (on PATH, or a path such as target/release/mountsim)

Example: ros2 launch launch_configs/mount_sim.launch.py config:=c1 record:=bags/c1_live
"""

import os

import yaml
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, OpaqueFunction
from launch.substitutions import LaunchConfiguration

HERE = os.path.dirname(os.path.abspath(__file__))


def command(context):
    """The mountsim command line for the chosen config and parameters."""
    get = lambda name: LaunchConfiguration(name).perform(context)
    with open(get("params") or os.path.join(HERE, "mount_sim_params.yaml")) as f:
        params = yaml.safe_load(f)["mount_sim"]["ros__parameters"]
    cmd = [get("mountsim"), "run", get("config")]
    cmd += ["--domain-id", str(params.get("domain_id", 0))]
    if params.get("namespace"):
        cmd += ["--namespace", params["namespace"]]
    if params.get("rt_priority"):
        cmd += ["--rt-priority", str(params["rt_priority"])]
    if params.get("substeps"):
        cmd += ["--substeps", str(params["substeps"])]
    if params.get("engine"):
        cmd += ["--engine", params["engine"]]
    for topic in params.get("excitation_topics") or []:
        cmd += ["--excitation-topic", topic]
    for name, flag in (("stale_timeout", "--stale-timeout"), ("input_limit", "--input-limit"),
                       ("schedule_horizon", "--schedule-horizon")):
        if params.get(name) is not None:
            cmd += [flag, str(params[name])]
    if params.get("per_mount_topics"):
        cmd += ["--per-mount-topics"]
    if params.get("sim_time"):
        cmd += ["--sim-time", "--real-time-factor", str(params.get("real_time_factor", 1.0))]
    if get("record"):
        cmd += ["--record", get("record")]
    return [ExecuteProcess(cmd=cmd, output="screen", sigterm_timeout="10")]


def generate_launch_description():
    return LaunchDescription(
        [
            DeclareLaunchArgument("config", default_value="b0"),
            DeclareLaunchArgument("params", default_value=""),
            DeclareLaunchArgument("record", default_value=""),
            DeclareLaunchArgument("mountsim", default_value="mountsim"),
            OpaqueFunction(function=command),
        ]
    )
