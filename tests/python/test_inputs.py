"""Every bad input raises the exception it should, with a message naming what was wrong."""

import math

import numpy as np
import pytest

import mountsim


def test_a_model_that_is_not_one_names_the_field(tmp_path):
    with pytest.raises(mountsim.ConfigError, match="no_such_model"):
        mountsim.Model("no_such_model")
    text = mountsim.Model("a0").to_yaml().replace("mass: 1.0", "mass: -1.0", 1)
    assert "mass: -1.0" in text
    with pytest.raises(mountsim.ConfigError, match=r"field `mounts\[0\]"):
        mountsim.Model.from_yaml(text)
    with pytest.raises(mountsim.ConfigError, match="field"):
        mountsim.Model.from_yaml("{name: x, drive_unit: 3}")
    with pytest.raises(mountsim.ConfigError, match="missing.yaml"):
        mountsim.Model.from_yaml(str(tmp_path / "missing.yaml"))
    with pytest.raises(TypeError):
        mountsim.Model.from_yaml(42)
    assert issubclass(mountsim.ConfigError, mountsim.MountsimError)


@pytest.mark.parametrize(
    "input, output, freqs, damping, error, words",
    [
        ("torque.q", "total.force.z", [1.0], "structural", ValueError, "input `torque.q`"),
        ("force.z", "mount_9.force.z", [1.0], "structural", ValueError, "mount_9"),
        ("mount_7.actuator.force.z", "total.force.z", [1.0], "structural", ValueError, "mount_7"),
        ("force.z", "total.force.z", [1.0, math.nan], "structural", ValueError,
         r"frequencies_hz\[1\] is NaN"),
        ("force.z", "total.force.z", [-3.0], "structural", ValueError, "not negative"),
        ("force.z", "total.force.z", [1.0], "coulomb", ValueError, "damping `coulomb`"),
        ("force.z", "total.force.z", [[1.0, 2.0]], "structural", ValueError, "1-D"),
        # #33: a complex array was cast to its real part; 10⁷ frequencies had no cap.
        ("force.z", "total.force.z", np.array([1.0 + 2.0j]), "structural", ValueError, "complex"),
        ("force.z", "total.force.z", np.zeros(10**7), "structural", ValueError, "more than the limit"),
    ],
)
def test_frf_refuses_what_names_nothing(input, output, freqs, damping, error, words):
    with pytest.raises(error, match=words):
        mountsim.Model("a0").frf(input, output, freqs, damping)


def test_discrete_refuses_a_rate_that_is_not_one():
    # #33: 1e12 and 1e-300 were accepted; the CLI's rule is 1 Hz to 1 MHz.
    for rate in (0.0, -4000.0, math.nan, math.inf, 1e12, 1e-300, 3.0):
        with pytest.raises(ValueError, match="rate_hz"):
            mountsim.Model("a0").discrete(rate)
    with pytest.raises(ValueError, match="output `total.force.w`"):
        mountsim.Model("a0").discrete(outputs=["total.force.w"])


@pytest.mark.parametrize(
    "kwargs, error, words",
    [
        ({"duration": -1.0}, ValueError, "positive number of seconds"),
        ({"duration": math.nan}, ValueError, "positive number of seconds"),
        ({"duration": 1e9}, ValueError, "beyond the limit"),
        ({"duration": 1e-6}, ValueError, "less than one tick"),
        ({"duration": 1e6}, ValueError, "GB of arrays"),
        ({"engine": "mujoco"}, ValueError, "engine `mujoco`"),
        ({"substeps": 0}, ValueError, "substeps 0"),
        ({"duration": "ten"}, ValueError, "could not convert"),
        ({"substeps": "many"}, ValueError, "substeps 'many'"),
        ({"delay": 0, "controller": lambda k, s: None}, ValueError, "at least 1 tick"),
        ({"delay": -2, "controller": lambda k, s: None}, ValueError, "at least 1 tick"),
        ({"delay": 1.5, "controller": lambda k, s: None}, ValueError, "whole number of ticks"),
        # #33: 10**9 aborted the interpreter (a 32 GB allocation); 2**65 was an OverflowError.
        ({"delay": 10**9, "controller": lambda k, s: None}, ValueError, "at most 4000 ticks"),
        ({"delay": 10**6, "controller": lambda k, s: None}, ValueError, "at most 4000 ticks"),
        ({"delay": 2**65, "controller": lambda k, s: None}, ValueError, "at most 4000 ticks"),
        ({"delay": 10**18, "controller": lambda k, s: None}, ValueError, "at most 4000 ticks"),
        ({"substeps": -3}, ValueError, "substeps -3"),
        ({"substeps": 5000}, ValueError, "substeps 5000"),
        ({"controller": 3}, TypeError, "step"),
        ({"rate_hz": -5.0}, mountsim.ConfigError, "rate_hz"),
        ({"excitation": [{"component": "torque.w", "signal": {"type": "sine"}}]},
         mountsim.ConfigError, "torque.w"),
        ({"excitation": "[{component: force.z, signal: {type: sine, frequency_hz: -1, "
                        "amplitude: 1}}]"}, mountsim.ConfigError, "frequency_hz"),
        ({"excitation": [{"component": "force.z", "signal": {"type": "sine", "amplitude": math.nan,
                                                             "frequency_hz": 10}}]},
         mountsim.ConfigError, "excitation"),
        ({"excitation": "/no/such/excitation.yaml"}, mountsim.ConfigError, "cannot read"),
    ],
)
def test_run_refuses_bad_settings(kwargs, error, words):
    settings = {"duration": 0.01, "engine": "linear", **kwargs}
    with pytest.raises(error, match=words):
        mountsim.run("b0", **settings)


def test_a_run_never_overwrites_a_bag_unasked(tmp_path):
    bag = tmp_path / "bag"
    mountsim.run("b0", duration=0.01, engine="linear", record=bag)
    with pytest.raises(mountsim.BagError, match="bag"):
        mountsim.run("b0", duration=0.01, engine="linear", record=bag)
    mountsim.run("b0", duration=0.02, engine="linear", record=bag, overwrite=True)
    assert len(mountsim.read_bag(bag)) == 80


def test_bags_that_cannot_be_read_name_their_file(tmp_path):
    with pytest.raises(mountsim.BagError, match="missing_bag"):
        mountsim.read_bag(tmp_path / "missing_bag")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(mountsim.BagError, match="junk.mcap"):
        mountsim.read_bag(junk)
    with pytest.raises(mountsim.BagError, match="junk.mcap"):
        mountsim.fft(junk)


def test_fft_refuses_what_names_nothing(tmp_path):
    bag = tmp_path / "bag"
    mountsim.run("b0", duration=0.5, engine="linear", record=bag)
    with pytest.raises(ValueError, match="nperseg 3"):
        mountsim.fft(bag, nperseg=3)
    # #33: these were OverflowErrors.
    for nperseg in (-1, 2**64, 10**30):
        with pytest.raises(ValueError, match="nperseg"):
            mountsim.fft(bag, nperseg=nperseg)
    assert len(mountsim.fft(bag, nperseg=np.int64(256)).frequency_hz) == 129
    with pytest.raises(ValueError, match="output `force.w`"):
        mountsim.fft(bag, output="force.w")
    with pytest.raises(mountsim.BagError, match="mount_9"):
        mountsim.fft(bag, mount="mount_9", nperseg=256)
    with pytest.raises(mountsim.BagError, match="fewer than one segment"):
        mountsim.fft(bag, nperseg=1 << 16)


def test_a_delay_may_be_a_numpy_integer_and_a_second_of_ticks_at_most():
    """numpy's integers are integers (#33), and the bound is the library's: a second at the rate."""
    run = mountsim.run("b0", duration=0.01, engine="linear", controller=lambda k, s: None,
                       delay=np.int64(2))
    assert len(run.t) == 40
    mountsim.run("b0", duration=0.01, engine="linear", controller=lambda k, s: None, delay=4000)
    with pytest.raises(ValueError, match="at most 2000 ticks"):
        mountsim.run("b0", duration=0.01, engine="linear", rate_hz=2000.0,
                     controller=lambda k, s: None, delay=2001)
