"""Runs the C++ GoogleTest suite (built by the editable install) through CTest."""

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def build_dir() -> Path:
    tag = f"cp{sys.version_info.major}{sys.version_info.minor}"
    found = sorted((ROOT / "build").glob(f"{tag}-*/CTestTestfile.cmake"))
    assert found, f"no build tree with C++ tests under {ROOT / 'build'}; run bash .ci/setup.sh"
    return found[0].parent


def test_cpp_suite_passes():
    ctest = shutil.which("ctest") or str(Path(sys.executable).parent / "ctest")
    r = subprocess.run([ctest, "--test-dir", str(build_dir()), "--output-on-failure", "-j2",
                        "--timeout", "300"],
                       capture_output=True, text=True, timeout=1200)
    tail = "\n".join(r.stdout.splitlines()[-30:])
    assert r.returncode == 0, f"C++ tests failed:\n{tail}\n{r.stderr}"
    assert "100% tests passed" in r.stdout, tail
