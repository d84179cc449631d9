"""The Python package's tests run against the installed package (`pip install ./python`) and the
command line it must agree with (MOUNTSIM_BIN, as .ci/test sets it; else target/debug)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "examples" / "python"))


def binary(env: str, default: Path) -> Path:
    path = Path(os.environ.get(env, default))
    if not path.exists():
        pytest.fail(f"{path} is not built ({env}): run .ci/test, which builds it")
    return path


@pytest.fixture(scope="session")
def cli():
    """Runs `mountsim ARGS…` and returns its stdout; a failure fails the test with its stderr."""
    path = binary("MOUNTSIM_BIN", REPO / "target" / "debug" / "mountsim")

    def run(*args: str) -> str:
        done = subprocess.run([str(path), *map(str, args)], capture_output=True, text=True,
                              timeout=600)
        assert done.returncode == 0, f"mountsim {' '.join(map(str, args))}: {done.stderr}"
        return done.stdout

    return run


@pytest.fixture(scope="session")
def examples_dir() -> Path:
    """The Rust examples' binaries (`cargo build --examples`)."""
    return binary("MOUNTSIM_EXAMPLES", REPO / "target" / "debug" / "examples")
