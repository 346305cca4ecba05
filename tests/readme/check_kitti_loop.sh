#!/usr/bin/env bash
# The README's loop on real data: the KITTI raw drive imported twice (even frames = the mapping
# session, odd frames = the query), the map from the even frames with their OXTS poses, the odd
# frames replayed against it and evaluated against OXTS. KITTI's OXTS stamps are not those of the
# cameras: the evaluation interpolates the reference at the estimate's stamps (issue 17) and must
# evaluate every localized pose. Exits 77 (skipped) when the drive is absent.
#   check_kitti_loop.sh SOURCE_DIR BUILD_DIR DRIVE_DIR WORK_DIR
set -euo pipefail
SRC=$(realpath "$1")
BUILD=$(realpath "$2")
DRIVE=$3
WORK=$4
if [ ! -d "$DRIVE/image_00/data" ]; then
  echo "SKIPPED: KITTI data absent: $DRIVE"
  exit 77
fi
rm -rf "$WORK"
mkdir -p "$WORK"
cd "$WORK"
mozard=$BUILD/tools/mozard
map_tool=$BUILD/mapdb/mozard-map
run() { echo "\$ $*"; "$@" > step.out 2>&1 || { cat step.out; echo "failed: $*"; exit 1; }; tail -n 4 step.out; }
run "$mozard" import kitti-raw "$DRIVE" --out kitti/map --name kitti-even --every 2 --offset 0
run "$mozard" import kitti-raw "$DRIVE" --out kitti/query --name kitti-odd --every 2 --offset 1
run "$map_tool" create kitti.db
run "$map_tool" add-session kitti.db kitti/map
run "$mozard" replay --map kitti.db --session kitti/query --config "$SRC/config/localizer.yaml" --out q.tum \
  --frames q.frames.jsonl
run "$mozard" eval --estimate q.tum --reference kitti/query/ground_truth.tum --frames q.frames.jsonl --json eval.json
cp step.out eval.txt
python3 - eval.json q.frames.jsonl <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
frames = [json.loads(l) for l in open(sys.argv[2]) if l.strip()]
localized = sum(1 for f in frames if f.get("localized"))
print(f"KITTI loop: recall {100 * r['recall']:.2f} %, evaluated {r['evaluated']} of {r['estimate_poses']} poses "
      f"({r['interpolated']} interpolated; {r['without_reference']} without a reference, {r['not_localized']} not "
      f"localized, {r['without_status']} without a status); {localized} of {len(frames)} frames localized; "
      f"planar median {r['planar_m']['median']:.3f} m")
assert r["without_status"] == 0, "estimates without a frame status"
# Every localized pose with the reference around it is evaluated: only the ends of the drive may
# lie beyond the OXTS packets.
assert r["without_reference"] <= 2, f"{r['without_reference']} poses without a reference"
assert r["evaluated"] + r["not_localized"] + r["without_reference"] == r["estimate_poses"]
assert r["recall"] >= 0.85, f"recall {r['recall']}"
assert r["planar_m"]["median"] <= 0.3, r["planar_m"]
PY
grep -q "evaluated .* of .* estimated poses" eval.txt
