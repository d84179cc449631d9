"""The Python examples: the adaptive notch of examples/active_notch.rs, and the paper's A0/A1
figure."""

import subprocess

import pytest

import a0_vs_a1
import active_notch


def test_the_python_notch_removes_60_db_and_is_the_rust_notch(examples_dir, tmp_path):
    notch, run = active_notch.run(duration=6.0, record=str(tmp_path / "python"))
    assert notch.removed_db() >= 60.0, f"{notch.removed_db():.1f} dB"
    assert run.commands["applied_at_stamp"] == 6 * 4000 - 2 * 4000 - 1
    # The same controller in Rust, in the same loop: the same bag, byte for byte.
    done = subprocess.run(
        [str(examples_dir / "active_notch"), "--offline", "--duration", "6", "--record",
         str(tmp_path / "rust")],
        capture_output=True, text=True, timeout=600,
    )
    assert done.returncode == 0, done.stderr
    python, rust = (next((tmp_path / d).glob("*.mcap")).read_bytes() for d in ("python", "rust"))
    assert python == rust


def test_the_a0_a1_figure_shows_the_papers_band(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    out = tmp_path / "fig.png"
    assert a0_vs_a1.main(["--out", str(out)]) == 0
    assert out.stat().st_size > 10_000
    printed = capsys.readouterr().out
    lo, hi = (float(x) for x in printed.split("from ")[1].split(" Hz")[0].split(" to "))
    # The paper: about 561 to 812 Hz.
    assert abs(lo - 561) <= 3 and abs(hi - 812) <= 3, printed
