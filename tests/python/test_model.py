"""The exact model from Python against the command line's own output and the paper's numbers."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest

import mountsim


def read_csv(path: Path):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


@pytest.mark.parametrize(
    "config, input, output, damping",
    [
        ("a0", "force.z", "total.force.z", "structural"),
        ("a1", "force.z", "mount_1.force.z", "viscous"),
        ("b0", "torque.x", "mount_2.torque.y", "structural"),
        ("b0h", "mount_2.actuator.force.z", "total.force.z", "model"),
    ],
)
def test_frf_equals_the_cli_csv_to_1e_12(cli, tmp_path, config, input, output, damping):
    out = tmp_path / "frf.csv"
    cli("frf", config, "--input", input, "--output", output, "--from", "1", "--to", "1000",
        "--step", "0.5", "--damping", damping, "--csv", out)
    table = read_csv(out)
    h = mountsim.Model(config).frf(input, output, table["frequency_hz"], damping)
    assert h.dtype == np.complex128 and h.shape == table["frequency_hz"].shape
    expected = table["magnitude"] * np.exp(1j * np.radians(table["phase_deg"]))
    error = np.abs(h - expected) / np.abs(expected)
    assert error.max() <= 1e-12, f"worst relative error {error.max():e}"


def test_modes_equal_the_cli_and_the_paper(cli):
    report = json.loads(cli("modes", "a0", "--json"))
    modes = mountsim.Model("a0").modes()
    np.testing.assert_allclose(
        modes.frequency_hz, [m["frequency_hz"] for m in report["modes"]], rtol=1e-12
    )
    assert modes.label == [m["label"] for m in report["modes"]]
    # The paper's Model A: the drive unit at 29.7 Hz, the mounts at ≈653 Hz; 533/923 Hz retuned.
    assert abs(modes.frequency_hz[0] - 29.7) < 0.1 and modes.label[0] == "drive_unit z"
    np.testing.assert_allclose(modes.frequency_hz[1:], [652.3, 653.0], atol=0.1)
    np.testing.assert_allclose(mountsim.Model("a1").modes().frequency_hz[1:], [533, 923], atol=1)
    # Mass-normalised shapes over the coordinates, one per mode.
    assert modes.shape.shape == (3, len(mountsim.Model("a0").coordinates))
    rubber = mountsim.Model("b0h").modes()
    assert rubber.damping_ratio is not None and (rubber.damping_ratio > 0).all()
    assert modes.damping_ratio is None


def test_statics_carry_the_weight():
    model = mountsim.Model("a0")
    statics = model.statics()
    assert statics.loads.shape == (2, 6) and statics.mounts == ["mount_1", "mount_2"]
    # Two identical mounts share the weight equally; each load presses on the base (−z).
    assert statics.loads[0, 2] == pytest.approx(statics.loads[1, 2], rel=1e-12)
    assert statics.loads[0, 2] < 0
    assert statics.displacement.shape == (len(model.coordinates),)


def test_discrete_reproduces_the_linear_engines_steps():
    """The ZOH matrices stepped in numpy give what the linear engine's run recorded, tick by
    tick, for every mount's six components and the total, from the drive unit's applied wrench."""
    model = mountsim.Model("b0")
    run = mountsim.run(model, duration=0.25, engine="linear")
    ss = model.discrete()
    assert ss.dt == 1 / model.rate_hz
    A, B, C, D = ss
    assert A.shape[0] == A.shape[1] == B.shape[0] == C.shape[1]
    y = ss.step(run.applied)
    recorded = run.force.reshape(len(run), -1)
    dynamic = np.abs(recorded - ss.offset).max()
    assert dynamic > 1.0, "the chirp moved nothing"
    np.testing.assert_allclose(y, recorded, rtol=0, atol=1e-9 * dynamic)
    total = model.discrete(inputs=mountsim.COMPONENTS, outputs=["total.force.z", "total.torque.x"])
    np.testing.assert_allclose(
        total.step(run.applied), run.total[:, [2, 3]], rtol=0, atol=1e-9 * np.abs(run.total).max()
    )


def test_discrete_with_an_actuator_has_its_feedthrough():
    model = mountsim.Model("b0")
    ss = model.discrete(inputs=["mount_2.actuator.force.z"],
                        outputs=["mount_2.force.z", "mount_1.force.z"])
    assert ss.D.shape == (2, 1)
    assert ss.D[0, 0] != 0 and ss.D[1, 0] == 0
    # The same matrices the frequency response evaluates: H(z) = C (zI − A)⁻¹ B + D at 300 Hz.
    f = 300.0
    z = np.exp(2j * np.pi * f * ss.dt)
    h = ss.C @ np.linalg.solve(z * np.eye(len(ss.A)) - ss.A, ss.B) + ss.D
    assert np.all(np.isfinite(h))


def test_a_model_from_yaml_text_and_overrides():
    text = mountsim.Model("a0").to_yaml()
    again = mountsim.Model.from_yaml(text)
    assert again.name == "a0" and again.to_yaml() == text
    faster = again.with_overrides(rate_hz=8000)
    assert faster.rate_hz == 8000 and again.rate_hz != 8000
