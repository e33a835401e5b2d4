"""Fixtures of the Python tier (run by tools/python_tests.sh).

BRUME_CLI is the `brume` binary the module is checked against (default: the workspace's
target/release/brume); BRUME_ROOT the repository (default: two folders up from here).
"""

import os
import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(os.environ.get("BRUME_ROOT", Path(__file__).resolve().parents[3]))
CLI = Path(os.environ.get("BRUME_CLI", ROOT / "target" / "release" / "brume"))
SHARED = ROOT.parent / "shared"


@pytest.fixture(scope="session")
def root():
    return ROOT


@pytest.fixture(scope="session")
def shared():
    if not SHARED.is_dir():
        pytest.skip(f"{SHARED} (the shared assets) is missing")
    return SHARED


@pytest.fixture(scope="session")
def cli():
    if not CLI.is_file():
        pytest.fail(f"{CLI} is missing: build it with `cargo build --release -p brume-cli` (or set BRUME_CLI)")

    def run(*args, expect_ok=True):
        proc = subprocess.run([str(CLI), *map(str, args)], capture_output=True, text=True, timeout=600)
        if expect_ok and proc.returncode != 0:
            raise AssertionError(f"brume {' '.join(map(str, args))} failed ({proc.returncode}): {proc.stderr}")
        return proc

    return run


def cli_error(proc):
    """The message of the CLI's `brume: error: ...` line."""
    assert proc.returncode != 0, f"the CLI accepted the input: {proc.stderr}"
    lines = [line for line in proc.stderr.splitlines() if line.startswith("brume: error: ")]
    assert len(lines) == 1, proc.stderr
    return lines[0][len("brume: error: "):]


def without_position(message):
    """A parse error's message without its `:line:column` (a dict has no lines)."""
    return re.sub(r"(\.toml):\d+:\d+:", r"\1:", message, count=1)
