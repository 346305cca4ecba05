#!/bin/sh
# Soak test of mozardd: one long simulated drive (default 8 km of road, about 20 minutes of
# driving in its session s2) fed at maximum speed; the daemon's resident memory is sampled every
# second. Prints a summary and writes rss.csv (seconds since start, RSS in KiB, frames).
#   [TILE_CACHE_MIB=256] tests/daemon/soak.sh [BUILD_DIR] [WORK_DIR] [KM]
# Result of a run goes into docs/benchmarks.md ("mozardd soak").
set -eu
build=${1:-build}
work=${2:-/tmp/mozard_soak}
km=${3:-8}
here=$(cd "$(dirname "$0")" && pwd)
mozard=$build/tools/mozard
mozardd=$build/server/daemon/mozardd
mkdir -p "$work"
sh "$here/make_world.sh" "$mozard" "$build/mapdb/mozard-map" "$work/world" "$km"
cat > "$work/mozardd.yaml" <<YAML
daemon:
  port: 0
  map: $work/world/map.mzmap
  localizer: $here/localizer.yaml
  rig: $work/world/s2/session.yaml
  token: soak
  tile_cache_mib: ${TILE_CACHE_MIB:-256}
YAML
"$mozardd" --config "$work/mozardd.yaml" --log-level warn > "$work/mozardd.out" 2> "$work/mozardd.err" &
pid=$!
trap 'kill $pid 2>/dev/null || true' EXIT
for _ in $(seq 50); do grep -q listening "$work/mozardd.out" 2>/dev/null && break; sleep 0.1; done
url=$(sed -n 's/.*listening on \(http:[^ ]*\).*/\1/p' "$work/mozardd.out")
echo "t_s,rss_kib,frames" > "$work/rss.csv"
start=$(date +%s)
(
  while kill -0 $pid 2>/dev/null; do
    rss=$(awk '/^VmRSS/ {print $2}' /proc/$pid/status 2>/dev/null || echo 0)
    frames=$(curl -s "$url/metrics" | sed -n 's/^mozard_frames_total \([0-9]*\)/\1/p')
    echo "$(( $(date +%s) - start )),$rss,${frames:-0}" >> "$work/rss.csv"
    sleep 1
  done
) &
sampler=$!
"$mozard" feed --session "$work/world/s2" --url "$url" --speed max --token soak \
  --out "$work/trajectory.tum" | tee "$work/feed.log"
sleep 2
kill -TERM $pid
wait $pid || true
wait $sampler 2>/dev/null || true
trap - EXIT
awk -F, 'NR == 2 { first = $2 } NR > 1 { if (min == "" || $2 < min) min = $2; if ($2 > max) max = $2;
  n++; last = $2; if (n == 10) ten = $2; frames = $3 }
  END { printf "samples %d, frames %d, RSS KiB: first %d, after 10 s %d, min %d, max %d, last %d\n",
        n, frames, first, ten, min, max, last }' "$work/rss.csv"
cat "$work/mozardd.out"
