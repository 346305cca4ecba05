#!/bin/sh
# Test fixture: a small simulated city (2 sessions) and a map built from session s1 with its
# reference poses.   make_world.sh MOZARD MOZARD_MAP DIR [KM]
set -eu
mozard=$1 mozard_map=$2 dir=$3 km=${4:-0.5}
# Reused only when newer than both tools: a world made by an older build (an older map schema,
# another simulator) is made again.
if [ -f "$dir/map.mzmap" ] && [ -d "$dir/s2" ] && [ "$dir/map.mzmap" -nt "$mozard" ] &&
  [ "$dir/map.mzmap" -nt "$mozard_map" ]; then
  exit 0
fi
rm -rf "$dir"
mkdir -p "$dir"
"$mozard" sim --out "$dir" --km "$km" --sessions 2 --seed 7 > "$dir/sim.log"
geo() { sed -n "/^geo_reference:/,/^[a-z]/s/^  $1: *//p" "$dir/s1/session.yaml"; }
"$mozard_map" create --geo "$(geo latitude_deg)" "$(geo longitude_deg)" "$(geo altitude_m)" \
  --name daemon-test "$dir/map.tmp" > /dev/null
"$mozard_map" add-session "$dir/map.tmp" "$dir/s1" --plugins raw > "$dir/map.log"
mv "$dir/map.tmp" "$dir/map.mzmap"
