"""The ROS-side files in launch_configs/, checked without a ROS installation: the launch file's logic
runs against stand-ins for the `launch` API, the parameters parse, and the Foxglove layout plots the
topics of the bag contract."""

import importlib.util
import json
import sys
import types
from pathlib import Path

import yaml

LAUNCH_CONFIGS = Path(__file__).resolve().parents[2] / "launch_configs"


def load_launch_file(arguments: dict):
    """Imports mount_sim.launch.py with minimal stand-ins for launch, launch.actions and
    launch.substitutions, whose LaunchConfiguration resolves from `arguments`."""
    launch = types.ModuleType("launch")
    actions = types.ModuleType("launch.actions")
    substitutions = types.ModuleType("launch.substitutions")

    class Recorder:
        def __init__(self, *args, **kwargs):
            self.args, self.kwargs = args, kwargs

    class LaunchConfiguration:
        def __init__(self, name):
            self.name = name

        def perform(self, context):
            return arguments.get(self.name, "")

    launch.LaunchDescription = Recorder
    actions.DeclareLaunchArgument = Recorder
    actions.ExecuteProcess = Recorder
    actions.OpaqueFunction = Recorder
    substitutions.LaunchConfiguration = LaunchConfiguration
    sys.modules.update({"launch": launch, "launch.actions": actions, "launch.substitutions": substitutions})
    spec = importlib.util.spec_from_file_location("mount_sim_launch", LAUNCH_CONFIGS / "mount_sim.launch.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_launch_file_starts_the_binary_with_the_chosen_config():
    module = load_launch_file({"config": "c1", "record": "bags/live", "mountsim": "target/release/mountsim"})
    description = module.generate_launch_description()
    declared = [a.args[0] for a in description.args[0] if a.args and isinstance(a.args[0], str)]
    assert declared == ["config", "params", "record", "mountsim"]
    (process,) = module.command(context=None)
    cmd = process.kwargs["cmd"]
    assert cmd[:3] == ["target/release/mountsim", "run", "c1"]
    assert cmd[cmd.index("--domain-id") + 1] == "0"
    assert cmd[cmd.index("--record") + 1] == "bags/live"
    assert cmd[cmd.index("--engine") + 1] == "rapier"


def test_every_parameter_reaches_the_command_line(tmp_path):
    params = yaml.safe_load((LAUNCH_CONFIGS / "mount_sim_params.yaml").read_text())
    p = params["mount_sim"]["ros__parameters"]
    p.update(per_mount_topics=True, sim_time=True, real_time_factor=2.0,
             excitation_topics=["/a/torque", "/b/torque"], schedule_horizon=0.25)
    custom = tmp_path / "params.yaml"
    custom.write_text(yaml.safe_dump(params))
    module = load_launch_file({"config": "b0", "params": str(custom), "mountsim": "mountsim"})
    (process,) = module.command(context=None)
    cmd = process.kwargs["cmd"]
    assert "--per-mount-topics" in cmd and "--sim-time" in cmd
    assert cmd[cmd.index("--real-time-factor") + 1] == "2.0"
    assert cmd[cmd.index("--schedule-horizon") + 1] == "0.25"
    assert cmd[cmd.index("--stale-timeout") + 1] == "0.5"
    assert [cmd[i + 1] for i, a in enumerate(cmd) if a == "--excitation-topic"] == ["/a/torque", "/b/torque"]


def test_parameters_file_parses():
    params = yaml.safe_load((LAUNCH_CONFIGS / "mount_sim_params.yaml").read_text())["mount_sim"]["ros__parameters"]
    assert params["engine"] in ("rapier", "linear")
    assert isinstance(params["domain_id"], int)


def test_foxglove_layout_plots_the_contract_topics():
    layout = json.loads((LAUNCH_CONFIGS / "foxglove_layout.json").read_text())
    paths = [p["value"] for panel in layout["configById"].values() for p in panel["paths"]]
    assert any(p.startswith("/mount/force{header.frame_id==\"mount_1\"}") for p in paths)
    assert any(p.startswith("/mount/total_force.") for p in paths)
    assert any(p.startswith("/excitation/applied.") for p in paths)
    assert set(layout["configById"]) <= {layout["layout"]["first"], *layout["layout"]["second"].values()}
