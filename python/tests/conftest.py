"""What the tests share: the command-line tool they compare against and the tube mesh it
makes (the CLI's own `mesh tube`, so both sides read the same file)."""
import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CLI = Path(os.environ.get("MODALFLEX_BIN", ROOT / "target" / "release" / "modalflex"))
#: The test tube: outer and inner diameter, length, element size (m).
OD, ID, L, H = 0.018, 0.009, 0.025, 0.005


def cli(*args, check=True):
    """Runs the CLI; with ``check`` a non-zero exit fails the test with its stderr."""
    r = subprocess.run([str(CLI), *map(str, args)], capture_output=True, text=True)
    if check and r.returncode != 0:
        raise AssertionError(r.stderr)
    return r


@pytest.fixture(scope="session")
def tube(tmp_path_factory):
    """The Tet10 test tube written by `modalflex mesh tube`."""
    path = tmp_path_factory.mktemp("tube") / "tube.msh"
    cli("mesh", "tube", "--outer-diameter", OD, "--inner-diameter", ID, "--length", L,
        "--size", H, "--order", 2, "-o", path)
    return path
