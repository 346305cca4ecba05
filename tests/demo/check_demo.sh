#!/usr/bin/env bash
# Runs `mozard demo --quick` and checks that the report holds the table, the plots and sane numbers.
set -euo pipefail
MOZARD=$1
OUT=$2
cd "$(dirname "$0")/../.."   # the source tree, so config/localizer.yaml is used
"$MOZARD" demo --quick --out "$OUT" --json "$OUT.json"
for f in report.md report.json recall.svg error_over_distance.svg map.db; do
  [ -s "$OUT/$f" ] || { echo "missing $OUT/$f"; exit 1; }
done
grep -q "Recall \[%\]" "$OUT/report.md"
grep -q "MOZARD" "$OUT/report.md"
grep -q "VIZARD" "$OUT/report.md"
# Every run has a recall in [0, 1] and MOZARD's recall is at least VIZARD's on the same map and session.
python3 - "$OUT/report.json" <<'PY'
import json, sys
runs = json.load(open(sys.argv[1]))["runs"]
assert runs, "no runs"
by = {(r["system"], r["map"], r["session"]): r for r in runs}
for (system, m, s), r in by.items():
    rec = r["eval"]["recall"]
    assert 0.0 <= rec <= 1.0 + 1e-9, (system, m, s, rec)
    if system == "MOZARD":
        v = by[("VIZARD", m, s)]["eval"]["recall"]
        assert rec + 1e-9 >= v - 0.02, f"MOZARD recall {rec} below VIZARD {v} on {m} {s}"
print("demo report ok:", len(runs), "runs")
PY
