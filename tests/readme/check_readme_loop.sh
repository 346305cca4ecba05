#!/usr/bin/env bash
# Runs the README's loop ("The whole loop on your own data") as written, in a fresh folder that
# looks like a clone's root after the build (build/ and config/ of this tree), and checks what
# each command leaves: the map took the session's geo-reference and has the layers the default
# config localizes with, the replay localized, the evaluation covered every pose.
#   check_readme_loop.sh SOURCE_DIR BUILD_DIR WORK_DIR
set -euo pipefail
SRC=$(realpath "$1")
BUILD=$(realpath "$2")
WORK=$3
rm -rf "$WORK"
mkdir -p "$WORK"
WORK=$(realpath "$WORK")
ln -s "$BUILD" "$WORK/build"
ln -s "$SRC/config" "$WORK/config"
cd "$WORK"

# The block between the markers, without the fences; each line is one command.
sed -n '/^<!-- readme-loop -->$/,/^<!-- \/readme-loop -->$/p' "$SRC/README.md" | grep -v '^<!--' | grep -v '^```' > loop.sh
[ "$(grep -c . loop.sh)" -ge 5 ] || { echo "README.md: the loop block has $(grep -c . loop.sh) commands"; cat loop.sh; exit 1; }
n=0
while IFS= read -r cmd; do
  [ -n "$cmd" ] || continue
  n=$((n + 1))
  echo "\$ $cmd"
  # As a user would type it (comments included); the output is kept for the checks.
  if ! bash -c "$cmd" > "step$n.out" 2>&1 < /dev/null; then
    cat "step$n.out"
    echo "README command $n failed: $cmd"
    exit 1
  fi
  tail -n 3 "step$n.out"
done < loop.sh

# The map: the first session's geo-reference and the default config's layers.
map=$(grep -o 'mozard-map create [^ ]*' loop.sh | awk '{print $3}')
lat=$(sqlite3 "$map" "SELECT value FROM meta WHERE key = 'geo_latitude_deg'")
[ -n "$lat" ] || { echo "$map has no geo-reference"; exit 1; }
build/mapdb/mozard-map stats "$map" --json > stats.json
python3 - stats.json "$SRC/config/localizer.yaml" <<'PY'
import json, sys
layers = json.load(open(sys.argv[1]))["layers"]
assert "curb_splines" in layers and "landmarks" in layers, f"layers of the map: {sorted(layers)}"
PY
# The replay localized (no "cannot initialize" for the whole drive); the evaluation covered the
# drive: recall and the poses evaluated.
replay=$(grep -n 'mozard replay' loop.sh | cut -d: -f1)
if grep -q "no geo-reference" "step$replay.out"; then echo "replay: the map has no geo-reference"; exit 1; fi
eval_out="step$(grep -n 'mozard eval' loop.sh | cut -d: -f1).out"
python3 - "$eval_out" <<'PY'
import re, sys
text = open(sys.argv[1]).read()
recall = float(re.search(r"^recall\s+([0-9.]+) %", text, re.M).group(1))
m = re.search(r"evaluated (\d+) of (\d+) estimated poses", text)
evaluated, poses = int(m.group(1)), int(m.group(2))
print(f"README loop: recall {recall:.2f} %, {evaluated} of {poses} poses evaluated")
assert recall >= 90, f"recall {recall} %"
assert poses > 0 and evaluated >= 0.9 * poses, f"{evaluated} of {poses} poses evaluated"
PY
# Without a terminal the long commands print one line per stage (and per session), no live block
# (escape sequences) and none of the localizer's info logs (its state changes).
step() { echo "step$(grep -n "$1" loop.sh | head -1 | cut -d: -f1).out"; }
sim=$(step 'mozard sim'); add=$(step 'add-session'); rep=$(step 'mozard replay')
[ "$(grep -Ec '^\[[12]/2\] s[12] ' "$sim")" = 2 ] || { cat "$sim"; echo "sim: not one line per session"; exit 1; }
grep -q '^sessions (2 into my-city) done in ' "$sim" || { cat "$sim"; echo "sim: no stage line"; exit 1; }
grep -q '^commit (s1) done in ' "$add" || { cat "$add"; echo "add-session: no step lines"; exit 1; }
grep -q '^\[1/1\] s2: ' "$rep" && grep -q '^replay (s2) done in ' "$rep" || { cat "$rep"; echo "replay: no run line"; exit 1; }
for f in "$sim" "$add" "$rep"; do
  ! grep -q $'\033' "$f" || { echo "$f: escape sequences without a terminal"; exit 1; }
  ! grep -Eq '^info: |-> (tracking|dead_reckoning|lost)' "$f" || { cat "$f"; echo "$f: info logs on the console"; exit 1; }
done
echo "README loop ok: $n commands"
