#!/usr/bin/env bash
# Runs every benchmark executable that the build produced (bench/*), printing their tables.
set -euo pipefail
BUILD_DIR=${1:-build}
found=0
for exe in $(find "$BUILD_DIR/bench" -maxdepth 2 -type f -executable -name 'bench_*' | sort); do
  found=1
  echo "==== $exe"
  "$exe"
done
[ "$found" = 1 ] || { echo "bench.sh: no benchmarks found under $BUILD_DIR/bench" >&2; exit 1; }
