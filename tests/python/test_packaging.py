"""pliant as a user installs it: `pip install .` (a normal, non-editable wheel) into a fresh
environment works away from the source tree, and `python -m build --sdist` on a clean clone
makes a source distribution holding every file the build reads.

The wheel is built in the editable install's build folder (pyproject's build-dir): the same
CMake configuration, so nothing is compiled again. Building the sdist's own wheel from scratch
would be a second full C++ build (about 10 minutes on a 2-core machine) and is left to release
builds; instead the sdist is checked against the files the real build read (ninja's record of
every source and header, and CMake's of every CMake file)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import tarfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
BUILD_DIR = ROOT / "build" / f"cp{sys.version_info.major}{sys.version_info.minor}-cp{sys.version_info.major}{sys.version_info.minor}-{sysconfig.get_platform().replace('-', '_').replace('.', '_')}"


def run(*cmd, cwd=None, env=None, timeout=600) -> subprocess.CompletedProcess:
    out = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert out.returncode == 0, f"{' '.join(map(str, cmd))} failed:\n{out.stdout[-3000:]}\n{out.stderr[-3000:]}"
    return out


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """A fresh virtual environment with pliant installed by `pip install .`; its dependencies come
    from the test environment's site-packages (a path entry only: that environment's editable
    pliant hook is not loaded)."""
    venv = tmp_path_factory.mktemp("venv")
    run(sys.executable, "-m", "venv", "--without-pip", venv)
    python = venv / "bin" / "python"
    site = Path(run(python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])").stdout.strip())
    (site / "test-environment.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    env = {**os.environ, "CMAKE_BUILD_PARALLEL_LEVEL": os.environ.get("CMAKE_BUILD_PARALLEL_LEVEL", "1")}
    run(sys.executable, "-m", "pip", "--python", python, "install", "--no-build-isolation", "--no-deps",
        "--no-index", "--quiet", ROOT, env=env)
    return venv, python


def test_pip_install_puts_a_working_pliant_in_the_environment(installed, tmp_path):
    venv, python = installed
    probe = run(python, "-c", """
import pliant, pliant._core, pathlib
print(pliant.__file__)
print(pliant._core.__file__)
stubs = pathlib.Path(pliant._core.__file__).parent / "_core"
print(sorted(p.name for p in stubs.glob("*.pyi")))
print((pathlib.Path(pliant.__file__).parent / "py.typed").is_file())
print(pliant.default_bar().num_tets, pliant.robots.yumi().nq)
""", cwd=tmp_path).stdout.splitlines()
    site = str(venv)
    assert probe[0].startswith(site) and probe[1].startswith(site), probe  # not the source tree's
    assert probe[2] == str(sorted(["__init__.pyi", "control.pyi", "fem.pyi", "kinematics.pyi", "mesh.pyi",
                                   "stream.pyi"])), probe
    assert probe[3] == "True"
    assert probe[4] == "1458 14"  # the shipped meshes and robot description came along
    demo = run(venv / "bin" / "pliant", "demo", "--statics", cwd=tmp_path)
    assert "status            CONVERGED" in demo.stdout, demo.stdout


def build_inputs() -> set[str]:
    """Files of the checkout that the last build read (relative paths): every compiled source and
    included header (ninja's dependency log) and every CMake file (the re-run rule's inputs),
    except what git ignores."""
    assert (BUILD_DIR / "build.ninja").is_file(), f"no build in {BUILD_DIR}: run .ci/setup.sh"
    ninja = shutil.which("ninja", path=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}")
    assert ninja, "ninja (the build's generator) is not on PATH"
    deps = run(ninja, "-C", BUILD_DIR, "-t", "deps").stdout.split()
    rerun = (BUILD_DIR / "build.ninja").read_text().split("build build.ninja")[1].split("\n\n")[0]
    out = set()
    for token in deps + rerun.replace("$\n", " ").split():
        p = Path(token)
        if not p.is_absolute():
            p = (BUILD_DIR / p).resolve()
        if p.is_file() and ROOT in p.parents and BUILD_DIR not in p.parents:
            out.add(str(p.relative_to(ROOT)))
    # what git ignores (the virtual environment's CMake modules, say) is no part of the source
    ignored = subprocess.run(["git", "-C", str(ROOT), "check-ignore", "--stdin"], input="\n".join(sorted(out)),
                             capture_output=True, text=True).stdout.split()
    return out - set(ignored)


def test_sdist_of_a_clean_clone_holds_everything_the_build_reads(tmp_path):
    clone = tmp_path / "clone"
    run("git", "clone", "--quiet", "--no-hardlinks", ROOT, clone)
    run(sys.executable, "-m", "build", "--sdist", "--no-isolation", "--outdir", tmp_path / "dist", clone)
    (sdist,) = (tmp_path / "dist").glob("pliant-*.tar.gz")
    with tarfile.open(sdist) as tar:
        names = {n.split("/", 1)[1] for n in tar.getnames() if "/" in n}
    needed = build_inputs()
    assert {"CMakeLists.txt", "bindings/module.cpp", "cpp/CMakeLists.txt"} <= needed  # the record was read
    tracked = set(run("git", "ls-files", cwd=clone).stdout.split())
    needed |= {f for f in tracked if f.startswith(("python/pliant/", "meshes/")) or f in ("pyproject.toml", "README.md")}
    assert sorted(needed - names) == []
