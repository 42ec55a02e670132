#!/usr/bin/env bash
# Sets up pliant on a Debian 12 machine, installing only what is missing; safe to re-run.
#   1. Debian packages (apt-get, as root or through sudo)
#   2. a virtual environment .venv with the Python packages
#   3. the editable build of pliant (C++ core, the pliant._core module and the C++ tests)
set -euo pipefail
cd "$(dirname "$0")/.."

APT_PACKAGES=(build-essential cmake ninja-build pkg-config python3-venv python3-dev
  libeigen3-dev libsuitesparse-dev liburdfdom-dev coinor-libipopt-dev libassimp-dev
  libprotobuf-dev protobuf-compiler libgtest-dev libtinyxml-dev
  libopenblas0-pthread  # a fast, thread-safe BLAS for CHOLMOD's supernodal factorization
  libglu1-mesa libxcursor1 libxft2 libxinerama1  # what the gmsh wheel (unstructured test meshes) links
  chromium)  # the headless browser the GUI tests drive through Playwright

missing=()
for p in "${APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing Debian packages: ${missing[*]}"
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}" >/dev/null
fi

PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv"
  "$PY" -m venv .venv
fi
VPY=.venv/bin/python

# Python packages: build tools (the editable build runs without isolation) and test tools
REQS=(pip "scikit-build-core>=0.10" "nanobind>=2.0" ninja "cmake>=3.18" "numpy>=1.24" "scipy>=1.10" "pytest>=7"
  "pytest-timeout>=2.1" "gmsh>=4.11" "meshio>=5.3" h5py matplotlib nbclient nbformat ipykernel pyyaml "viser>=1.1" "playwright>=1.40" "mypy>=1.8" build
  "dask[distributed]>=2023.1" "pyarrow>=12")
stamp=.venv/.pliant-reqs
want="$(printf '%s\n' "${REQS[@]}")"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  echo "setup: installing Python packages into .venv"
  # (this machine's pip configuration may warn about unreachable extra indexes: not ours)
  "$VPY" -m pip install -q --upgrade "${REQS[@]}" 2>&1 | grep -v "^WARNING: Location" || true
  "$VPY" -c "import nanobind, numpy, scipy, pytest, pytest_timeout, gmsh" || { echo "setup: Python packages failed to install" >&2; exit 1; }
  printf '%s' "$want" > "$stamp"
fi

# editable build: incremental, so a re-run only rebuilds what changed
echo "setup: building pliant (editable)"
"$VPY" -m pip install -q --no-build-isolation --no-deps -e . 2>&1 | grep -v -e "^\s*$" -e "^WARNING: Location" || true
"$VPY" -c "import pliant" || { echo "setup: the build failed; rerun with: $VPY -m pip install --no-build-isolation -ve ." >&2; exit 1; }
echo "setup: ready (pliant $("$VPY" -c 'import pliant; print(pliant.__version__)'))"
