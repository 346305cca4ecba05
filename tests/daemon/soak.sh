#!/bin/sh
# Soak test of mozardd: one long simulated drive (default 8 km of road, about 20 minutes of
# driving in its session s2) fed at maximum speed LAPS times (default 2: lap n is the same
# session with its stamps shifted by n x 100000 s, so the estimator restarts and drives the same
# roads again); the daemon's resident memory is sampled every second. Prints a summary per lap
# and writes rss.csv (seconds since start, RSS in KiB, frames, lap).
#   [TILE_CACHE_MIB=256] [LAPS=2] tests/daemon/soak.sh [BUILD_DIR] [WORK_DIR] [KM]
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
laps=${LAPS:-2}
echo "t_s,rss_kib,frames,lap" > "$work/rss.csv"
echo 0 > "$work/lap"
start=$(date +%s)
(
  while kill -0 $pid 2>/dev/null; do
    rss=$(awk '/^VmRSS/ {print $2}' /proc/$pid/status 2>/dev/null || echo 0)
    frames=$(curl -s "$url/metrics" | sed -n 's/^mozard_frames_total \([0-9]*\)/\1/p')
    echo "$(( $(date +%s) - start )),$rss,${frames:-0},$(cat "$work/lap")" >> "$work/rss.csv"
    sleep 1
  done
) &
sampler=$!
: > "$work/feed.log"
lap=0
while [ $lap -lt "$laps" ]; do
  echo $((lap + 1)) > "$work/lap"
  "$mozard" feed --session "$work/world/s2" --url "$url" --speed max --token soak \
    --time-offset $((lap * 100000)) | tee -a "$work/feed.log"
  lap=$((lap + 1))
done
echo $((laps + 1)) > "$work/lap"
curl -s "$url/v1/status" > "$work/status.json"
sleep 2
kill -TERM $pid
wait $pid || true
wait $sampler 2>/dev/null || true
trap - EXIT
awk -F, 'NR > 1 && $4 >= 1 && $4 <= '"$laps"' { l = $4; n[l]++; if (!(l in min) || $2 < min[l]) min[l] = $2;
  if ($2 > max[l]) max[l] = $2; last[l] = $2; frames[l] = $3; if (!(l in t0)) t0[l] = $1; t1[l] = $1 }
  END { for (l = 1; l in n; l++)
          printf "lap %d: %d..%d s, frames up to %d, RSS MiB min %.1f, max %.1f, last %.1f\n",
                 l, t0[l], t1[l], frames[l], min[l] / 1024, max[l] / 1024, last[l] / 1024 }' \
  "$work/rss.csv"
cat "$work/mozardd.out"
