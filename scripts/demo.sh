#!/usr/bin/env bash
# The main job: MOZARD on the built-in synthetic city (the paper's Table I experiment).
#   scripts/demo.sh [BUILD_DIR] [OUT_DIR] [extra mozard demo flags, e.g. --quick]
set -euo pipefail
BUILD_DIR=${1:-build}
OUT_DIR=${2:-demo-out}
shift $(( $# > 2 ? 2 : $# ))
exec "$BUILD_DIR/tools/mozard" demo --out "$OUT_DIR" "$@"
