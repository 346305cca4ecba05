#!/usr/bin/env bash
# Builds the libFuzzer targets of tests/fuzz (clang-15, ASan + UBSan, in their own build folder,
# only the libraries they need) and runs each in turn on one core (docs/reliability.md).
#
#   scripts/fuzz.sh [BUILD_DIR]            environment: FUZZ_SECONDS (10) per target,
#                                          FUZZ_RUNS (unset: no limit) executions per target,
#                                          FUZZ_TARGETS (all) a space-separated selection
#
# Each target starts from its seed corpus (tests/fuzz/corpus/<target>, read only) and keeps what it
# finds in BUILD_DIR/corpus/<target>; a crashing input is written to BUILD_DIR/crashes/<target>/
# (add it to the seed corpus with a fix: it becomes a regression test of the normal build).
# Prints one line per target: executions, coverage (cov: edges, ft: features), corpus, crashes.
# Exit status 1 when any target crashed.
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/.." && pwd)"
BUILD="${1:-$ROOT/build-fuzz}"
SECONDS_PER_TARGET="${FUZZ_SECONDS:-10}"
ALL="$(sed -n '/^set(MOZARD_FUZZ_TARGETS/,/)/p' "$ROOT/tests/fuzz/CMakeLists.txt" | tr -d '()' |
       sed 's/set MOZARD_FUZZ_TARGETS//' | tr -s ' \n' ' ')"
TARGETS="${FUZZ_TARGETS:-$ALL}"

for tool in clang-15 clang++-15; do
  command -v "$tool" >/dev/null || { echo "fuzz: $tool missing (scripts/setup.sh installs it)" >&2; exit 1; }
done

if [ ! -f "$BUILD/CMakeCache.txt" ]; then
  cmake -S "$ROOT" -B "$BUILD" -DCMAKE_BUILD_TYPE=RelWithDebInfo \
    -DCMAKE_C_COMPILER=clang-15 -DCMAKE_CXX_COMPILER=clang++-15 \
    -DMOZARD_SANITIZE=ON -DMOZARD_FUZZ=ON -DMOZARD_BUILD_BENCHMARKS=OFF >/dev/null
fi
build_targets=()
for t in $TARGETS; do build_targets+=("fuzz_$t"); done
# FUZZ_BUILD=0: run the binaries as they are (while another build runs in the same folder).
if [ "${FUZZ_BUILD:-1}" != 0 ]; then
  cmake --build "$BUILD" -j "${FUZZ_JOBS:-2}" --target "${build_targets[@]}"
fi

# halt_on_error: the first ASan/UBSan report is a crash (as -fno-sanitize-recover makes UBSan).
# quarantine_size_mb: freed memory is kept poisoned for the next 16 MiB of frees (a use after free
# within one input is still caught) instead of ASan's 256 MiB, which made every allocation of
# yaml-cpp and SQLite touch fresh pages (session_yaml: 0.70 s of page faults per 10 000 inputs
# instead of 0.09 s, 470 MiB resident instead of 70).
export ASAN_OPTIONS="${ASAN_OPTIONS:-halt_on_error=1:detect_leaks=1:quarantine_size_mb=16}"
export UBSAN_OPTIONS="${UBSAN_OPTIONS:-halt_on_error=1:print_stacktrace=1}"
status=0
printf '%-14s %10s %8s %7s %8s %8s %7s %s\n' target execs exec/s time_s cov ft corpus crashes
for t in $TARGETS; do
  corpus="$BUILD/corpus/$t"
  crashes="$BUILD/crashes/$t"
  log="$BUILD/logs/$t.log"
  mkdir -p "$corpus" "$crashes" "$(dirname "$log")"
  # Inputs up to 4 KiB (text files, bodies, call sequences); a map file needs its seed's 30 KiB.
  max_len=4096
  [ "$t" = map_file ] && max_len=32768
  args=(-max_total_time="$SECONDS_PER_TARGET" -timeout=10 -rss_limit_mb=2048 -max_len="$max_len"
        -print_final_stats=1 -artifact_prefix="$crashes/")
  [ -n "${FUZZ_RUNS:-}" ] && args+=(-runs="$FUZZ_RUNS")
  rc=0
  started=$(date +%s)
  "$BUILD/tests/fuzz/fuzz_$t" "${args[@]}" "$corpus" "$ROOT/tests/fuzz/corpus/$t" >"$log" 2>&1 || rc=$?
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
  rate=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$log" | tail -1)
  last=$(grep -E '^#[0-9]+' "$log" | tail -1 || true)
  cov=$(sed -n 's/.* cov: \([0-9]*\).*/\1/p' <<<"$last")
  ft=$(sed -n 's/.* ft: \([0-9]*\).*/\1/p' <<<"$last")
  n_corpus=$(sed -n 's/.* corp: \([0-9]*\)\/.*/\1/p' <<<"$last")
  n_crashes=$(find "$crashes" -type f | wc -l)
  printf '%-14s %10s %8s %7s %8s %8s %7s %s\n' "$t" "${execs:-?}" "${rate:-?}" \
    "$(( $(date +%s) - started ))" "${cov:-?}" "${ft:-?}" "${n_corpus:-?}" "$n_crashes"
  if [ "$rc" -ne 0 ] || [ "$n_crashes" -ne 0 ]; then
    status=1
    echo "fuzz: $t failed (exit $rc): see $log and $crashes" >&2
  fi
done
echo "load average: $(cut -d' ' -f1-3 /proc/loadavg)"
exit $status
