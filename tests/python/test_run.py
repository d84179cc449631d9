"""Offline runs from Python: bit for bit what `mountsim run --offline` records (read back by rosbags,
which nobody here wrote), controllers under the Rust loop's rules, Ctrl-C and the GIL."""

import os
import signal
import threading
import time

import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

import mountsim

TONE = '[{component: force.z, signal: {type: sine, frequency_hz: 310, amplitude: 40}}]'


def read_with_rosbags(bag):
    """Every WrenchStamped message as {(topic, frame): (stamps, n × 6)}, read by rosbags."""
    out = {}
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for connection, _, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            w = msg.wrench
            stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            row = [w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z]
            stamps, rows = out.setdefault((connection.topic, msg.header.frame_id), ([], []))
            stamps.append(stamp)
            rows.append(row)
    return {k: (np.array(s, dtype=np.uint64), np.array(r)) for k, (s, r) in out.items()}


def same_bits(a, b):
    a, b = np.ascontiguousarray(a, dtype=np.float64), np.ascontiguousarray(b, dtype=np.float64)
    return a.shape == b.shape and np.array_equal(a.view(np.uint64), b.view(np.uint64))


@pytest.mark.parametrize(
    "config, engine, extra",
    [("b0", "rapier", []), ("b0", "linear", ["--excitation", TONE, "--rate", "2000"]),
     ("c1", "rapier", [])],
)
def test_an_offline_run_equals_the_cli_recording_bit_for_bit(cli, tmp_path, config, engine, extra):
    bag = tmp_path / "cli"
    cli("run", config, "--offline", "--engine", engine, "--duration", "0.5", "--record", bag, *extra)
    kwargs = {}
    if extra:
        kwargs = {"excitation": TONE, "rate_hz": 2000}
    mine = tmp_path / "python"
    run = mountsim.run(config, duration=0.5, engine=engine, record=mine, **kwargs)
    assert run.ticks == len(run) == int(0.5 * (2000 if extra else 4000))
    theirs = read_with_rosbags(bag)
    for i, mount in enumerate(run.mounts):
        stamps, wrench = theirs[("/mount/force", mount)]
        assert np.array_equal(stamps, run.stamp_ns)
        assert same_bits(wrench, run.force[:, i]), mount
    assert same_bits(theirs[("/mount/total_force", "base")][1], run.total)
    assert same_bits(theirs[("/excitation/applied", "drive_unit")][1], run.applied)
    # The bag the package records is the command line's, byte for byte.
    files = [sorted(d.glob("*.mcap")) for d in (bag, mine)]
    assert files[0][0].read_bytes() == files[1][0].read_bytes()
    # And our own reader gives the run back.
    back = mountsim.read_bag(mine)
    assert back.mounts == run.mounts and back.model.name == config
    assert same_bits(back.force, run.force) and np.array_equal(back.stamp_ns, run.stamp_ns)
    assert same_bits(back.total, run.total) and same_bits(back.applied, run.applied)


@pytest.fixture
def load_cells(tmp_path):
    """b0 with a noisy, biased 500 Hz load cell under mount_1, as a YAML file."""
    config = yaml.safe_load(mountsim.Model("b0").to_yaml())
    config["mounts"][0]["sensor"] = {
        "bandwidth_hz": 500.0,
        "noise_std": {"force": 1e-3, "torque": 1e-4},
        "bias": {"force": [0.0, 0.0, 3.0], "torque": [0.0, 0.0, 0.0]},
    }
    path = tmp_path / "b0_cells.yaml"
    path.write_text(yaml.safe_dump(config))
    return path


def test_load_cells_give_what_they_read_and_the_ideal_as_the_cli_records(cli, tmp_path, load_cells):
    bag = tmp_path / "cli"
    cli("run", load_cells, "--offline", "--engine", "linear", "--duration", "0.2", "--record", bag)
    run = mountsim.run(mountsim.Model.from_yaml(load_cells), duration=0.2, engine="linear")
    assert run.force_ideal is not None and run.force_ideal.shape == run.force.shape
    assert not np.array_equal(run.force[:, 0], run.force_ideal[:, 0])
    assert np.array_equal(run.force[:, 1], run.force_ideal[:, 1])
    theirs = read_with_rosbags(bag)
    for i, mount in enumerate(run.mounts):
        assert same_bits(theirs[("/mount/force", mount)][1], run.force[:, i])
        assert same_bits(theirs[("/mount/force_ideal", mount)][1], run.force_ideal[:, i])
    back = mountsim.read_bag(bag)
    assert same_bits(back.force_ideal, run.force_ideal)


def impulse_at(tick, mount="mount_2", stamped_for=None):
    """A controller that commands 50 N along z on `mount` once, answering tick `tick`'s sample."""
    seen = []

    def step(k, sample):
        seen.append((k, sample.tick, sample.stamp_ns, sample.force.copy(), sample.t))
        if k != tick:
            return None
        wrench = [0.0, 0.0, 50.0, 0.0, 0.0, 0.0]
        if stamped_for is None:
            return {mount: wrench}
        return [(mount, int(sample.stamp_ns + (stamped_for - k) * 250_000), wrench)]

    return step, seen


@pytest.mark.parametrize("delay", [1, 3])
def test_a_command_reaches_the_plant_delay_ticks_later(delay):
    quiet = mountsim.run("b0", duration=0.02, engine="linear")
    step, seen = impulse_at(10)
    run = mountsim.run("b0", duration=0.02, engine="linear", controller=step, delay=delay)
    # The controller saw every tick, in order, exactly what was recorded.
    assert [s[0] for s in seen] == list(range(len(run))) == [s[1] for s in seen]
    assert all(s[2] == run.stamp_ns[k] for k, s in enumerate(seen))
    assert [s[4] for s in seen] == list(run.t)
    assert all(same_bits(s[3], run.force[k]) for k, s in enumerate(seen))
    differs = np.flatnonzero(np.any(run.force != quiet.force, axis=(1, 2)))
    assert differs[0] == 10 + delay, differs[:3]
    assert run.commands == {"applied_on_arrival": 1, "applied_at_stamp": 0, "refused": 0}


def test_a_command_stamped_ahead_waits_for_its_tick():
    quiet = mountsim.run("b0", duration=0.02, engine="linear")
    step, _ = impulse_at(10, stamped_for=30)
    run = mountsim.run("b0", duration=0.02, engine="linear", controller=step)
    differs = np.flatnonzero(np.any(run.force != quiet.force, axis=(1, 2)))
    assert differs[0] == 30
    assert run.commands["applied_at_stamp"] == 1


def test_commands_the_plant_refuses_are_counted_not_applied():
    quiet = mountsim.run("b0", duration=0.01, engine="linear")
    run = mountsim.run("b0", duration=0.01, engine="linear",
                       controller=lambda k, s: {"mount_1": [float("nan")] + [0.0] * 5})
    assert run.commands["refused"] == len(run) - 1  # the last answer has no tick left
    assert np.array_equal(run.force, quiet.force) and np.isfinite(run.force).all()


def test_an_exception_in_the_controller_stops_the_run_with_its_tick(tmp_path):
    def step(tick, sample):
        if tick == 5:
            raise ZeroDivisionError("boom")

    bag = tmp_path / "bag"
    with pytest.raises(mountsim.ControllerError, match="tick 5") as caught:
        mountsim.run("b0", duration=1.0, engine="linear", controller=step, record=bag)
    assert isinstance(caught.value.__cause__, ZeroDivisionError)
    assert "boom" in str(caught.value)
    # The bag was finished, and holds the ticks up to the one that raised.
    assert len(mountsim.read_bag(bag)) == 6


@pytest.mark.parametrize(
    "answer, cause, words",
    [
        (lambda: {"mount_9": [0.0] * 6}, ValueError, "no mount `mount_9`"),
        (lambda: {"mount_1": [0.0] * 5}, TypeError, "6 numbers"),
        (lambda: 42, TypeError, "got int"),
        (lambda: [("mount_1", [0.0] * 6)], TypeError, "(mount, stamp_ns, wrench)"),
        (lambda: {7: [0.0] * 6}, TypeError, "index below 3"),
    ],
)
def test_a_wrong_answer_names_what_was_wrong(answer, cause, words):
    with pytest.raises(mountsim.ControllerError, match="tick 0") as caught:
        mountsim.run("b0", duration=0.01, engine="linear", controller=lambda k, s: answer())
    assert isinstance(caught.value.__cause__, cause)
    assert words in str(caught.value.__cause__)


def test_ctrl_c_in_the_controller_is_the_users_stop_not_a_controller_error(tmp_path):
    def step(tick, sample):
        if tick == 3:
            raise KeyboardInterrupt

    bag = tmp_path / "bag"
    with pytest.raises(KeyboardInterrupt):
        mountsim.run("b0", duration=1.0, engine="linear", controller=step, record=bag)
    assert len(mountsim.read_bag(bag)) == 4


@pytest.fixture
def ctrl_c():
    """Python's own SIGINT handler, which a process started in the background (CI) lacks: its
    shell ignores SIGINT there, and Python then leaves it ignored."""
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, before)


def test_ctrl_c_stops_a_long_run_cleanly(tmp_path, ctrl_c):
    bag = tmp_path / "bag"
    timer = threading.Timer(0.5, lambda: os.kill(os.getpid(), signal.SIGINT))
    started = time.monotonic()
    timer.start()
    with pytest.raises(KeyboardInterrupt):
        mountsim.run("b0", duration=600.0, engine="rapier", record=bag, keep=False)
    assert time.monotonic() - started < 30
    # A finished bag, read strictly.
    recording = mountsim.read_bag(bag)
    assert 0 < len(recording) < 600 * 4000


def test_the_gil_is_released_while_rust_steps():
    beats = []
    running = threading.Event()

    def beat():
        running.set()
        while running.is_set():
            beats.append(time.perf_counter())
            time.sleep(0.001)

    thread = threading.Thread(target=beat)
    thread.start()
    running.wait()
    begun = time.perf_counter()
    run = mountsim.run("b0", duration=30.0, engine="rapier", keep=False)
    ended = time.perf_counter()
    running.clear()
    thread.join()
    inside = [b for b in beats if begun + 0.05 < b < ended - 0.05]
    assert ended - begun > 0.2, f"the run took {ended - begun:.3f} s: too short to tell"
    # Held, the GIL would keep the thread from beating at all inside the run; released, it beats
    # every millisecond or so (a tenth of that is asked, for a loaded machine).
    assert len(inside) > 0.1 * (ended - begun - 0.1) / 0.001, (len(inside), ended - begun)
    assert run.ticks == 120000
