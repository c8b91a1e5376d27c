#!/usr/bin/env bash
# Installs what the side-by-side peers (Ceres, GTSAM, g2o) need; safe to run again.
#
#   bash benches/peers/install.sh          # then: bash benches/peers/build.sh
#
# - Debian packages: libceres-dev (2.1.0 in bookworm; pulls Eigen, glog, gflags,
#   SuiteSparse), cmake, g++, time (/usr/bin/time for peak RSS), and
#   libopenblas0-serial: a single-threaded OpenBLAS, so that CHOLMOD's BLAS is the same
#   on every machine (Debian's alternatives pick it, priority 90, over the base image's
#   generic ATLAS, 35, or the reference BLAS; within noise of ATLAS here, a few % faster).
#   Undo with: update-alternatives --config libblas.so.3-x86_64-linux-gnu (and liblapack).
#   `apt-get update` runs only when one of them is missing.
# - PyPI: gtsam==4.3.0 (the manylinux wheel, pulls numpy) and g2opy==2.3.0 (g2o's own
#   nanobind wheel, `import g2opy`; no CHOLMOD/CSparse inside, single-threaded), installed
#   into the `python3` on PATH (set PYTHON=... to choose another interpreter).
set -euo pipefail

GTSAM_VERSION=4.3.0
G2OPY_VERSION=2.3.0
APT_PACKAGES=(libceres-dev cmake g++ time libopenblas0-serial)
PYTHON=${PYTHON:-python3}
pip_version() { "$PYTHON" -c "import importlib.metadata as m; print(m.version('$1'))" 2>/dev/null || true; }
gtsam_version() { pip_version gtsam; }

missing=()
for p in "${APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  echo "install.sh: apt-get install ${missing[*]}"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}"
fi

if [[ "$(gtsam_version)" != "$GTSAM_VERSION" ]]; then
  echo "install.sh: pip install gtsam==$GTSAM_VERSION into $PYTHON"
  "$PYTHON" -m pip install -q --root-user-action=ignore "gtsam==$GTSAM_VERSION"
fi

if [[ "$(pip_version g2opy)" != "$G2OPY_VERSION" ]]; then
  echo "install.sh: pip install g2opy==$G2OPY_VERSION into $PYTHON"
  "$PYTHON" -m pip install -q --root-user-action=ignore "g2opy==$G2OPY_VERSION"
fi

echo "install.sh: ceres $(dpkg-query -W -f='${Version}' libceres-dev)," \
  "gtsam $(gtsam_version), g2opy $(pip_version g2opy) ($PYTHON)"
