#!/usr/bin/env bash
# Optional second g2o peer: builds g2o from its public source, OUTSIDE this repository, and
# our benches/peers/g2o_runner.cc against it (benches/peers/build-g2o/g2o_runner). Not part
# of build.sh or of the cargo workspace; g2o's code is never copied into the repo.
#
#   G2O_SRC=/work/g2o-src bash benches/peers/build_g2o.sh     # after install.sh
#
# - G2O_SRC (default: ../g2o-src beside the repository root) must hold a checkout of
#   RainerKuemmerle/g2o (its master; tested at commit 34013227, 2026-07). The script does not
#   download it.
# - g2o is configured Release in $G2O_SRC/build with only what the runner needs: core, stuff,
#   types_slam2d, types_slam3d, solver_eigen and solver_cholmod (no apps, examples, OpenGL,
#   OpenMP, CSparse or logging); g2o's own compiler flags (-O3, its SSE autodetection).
# - Debian bookworm's SuiteSparse 5.12 ships no CHOLMODConfig.cmake, which g2o's CMake
#   wants (the SuiteSparse::CHOLMOD target); a two-line one is written into the g2o build
#   directory and passed as CHOLMOD_DIR.
# - The compile runs at low priority (nice -n 19) and with JOBS=1 by default: the machine
#   is shared.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
G2O_SRC=${G2O_SRC:-$(dirname "$root")/g2o-src}
JOBS=${JOBS:-1}
if [[ ! -f "$G2O_SRC/g2o/core/sparse_optimizer.h" ]]; then
  echo "build_g2o.sh: no g2o checkout at $G2O_SRC (set G2O_SRC)" >&2
  exit 1
fi
G2O_BUILD="$G2O_SRC/build"
mkdir -p "$G2O_BUILD/cholmod-config"
cat > "$G2O_BUILD/cholmod-config/CHOLMODConfig.cmake" <<'EOF'
# Written by sextant's benches/peers/build_g2o.sh: Debian's SuiteSparse 5 has no CMake config.
find_path(CHOLMOD_INCLUDE_DIR cholmod.h PATH_SUFFIXES suitesparse REQUIRED)
find_library(CHOLMOD_LIBRARY cholmod REQUIRED)
if(NOT TARGET SuiteSparse::CHOLMOD)
  add_library(SuiteSparse::CHOLMOD UNKNOWN IMPORTED)
  set_target_properties(SuiteSparse::CHOLMOD PROPERTIES IMPORTED_LOCATION "${CHOLMOD_LIBRARY}"
                        INTERFACE_INCLUDE_DIRECTORIES "${CHOLMOD_INCLUDE_DIR}")
endif()
set(CHOLMOD_FOUND TRUE)
EOF
nice -n 19 cmake -S "$G2O_SRC" -B "$G2O_BUILD" -DCMAKE_BUILD_TYPE=Release -DBUILD_SHARED_LIBS=ON \
  -DCHOLMOD_DIR="$G2O_BUILD/cholmod-config" -DG2O_USE_CHOLMOD=ON -DG2O_USE_CSPARSE=OFF \
  -DG2O_USE_OPENGL=OFF -DG2O_USE_OPENMP=OFF -DG2O_USE_LOGGING=OFF -DG2O_BUILD_APPS=OFF \
  -DG2O_BUILD_EXAMPLES=OFF -DBUILD_UNITTESTS=OFF -DG2O_BUILD_BENCHMARKS=OFF \
  -DG2O_BUILD_SLAM2D_ADDON_TYPES=OFF -DG2O_BUILD_DATA_TYPES=OFF -DG2O_BUILD_SCLAM2D_TYPES=OFF \
  -DG2O_BUILD_SLAM3D_ADDON_TYPES=OFF -DG2O_BUILD_SBA_TYPES=OFF -DG2O_BUILD_ICP_TYPES=OFF \
  -DG2O_BUILD_SIM3_TYPES=OFF >/dev/null
grep -q "define G2O_HAVE_CHOLMOD 1" "$G2O_BUILD/g2o/config.h" ||
  { echo "build_g2o.sh: g2o was configured without CHOLMOD" >&2; exit 1; }
nice -n 19 cmake --build "$G2O_BUILD" -j "$JOBS" \
  --target types_slam2d types_slam3d solver_eigen solver_cholmod

nice -n 19 cmake -S "$here" -B "$here/build-g2o" -DCMAKE_BUILD_TYPE=Release -DPEERS_CERES=OFF \
  -DG2O_SOURCE_DIR="$G2O_SRC" -DG2O_BUILD_DIR="$G2O_BUILD" >/dev/null
nice -n 19 cmake --build "$here/build-g2o" -j "$JOBS" --target g2o_runner
echo "build_g2o.sh: $here/build-g2o/g2o_runner (g2o $(git -C "$G2O_SRC" rev-parse --short HEAD 2>/dev/null || echo '?'))"
