#!/usr/bin/env bash
# Builds benches/peers/build/ceres_runner (Release, -O3, no -march=native) with CMake
# and Debian's Ceres package config. Run install.sh first.
#
#   bash benches/peers/build.sh
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
cmake -S "$here" -B "$here/build" -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build "$here/build" -j 1
echo "build.sh: $here/build/ceres_runner"
