#!/usr/bin/env bash
# Runs `mozard demo --quick` and checks the report (report.md, report.html, report.json, plots),
# the console output without a terminal (one line per run, no localizer info line) and demo.log.
set -euo pipefail
MOZARD=$1
OUT=$2
cd "$(dirname "$0")/../.."   # the source tree, so config/localizer.yaml is used
"$MOZARD" demo --quick --out "$OUT" --json "$OUT.json" > "$OUT.console" 2>&1 || { cat "$OUT.console"; exit 1; }
cat "$OUT.console"
for f in report.md report.html report.json recall.svg error_over_distance.svg map.db demo.log; do
  [ -s "$OUT/$f" ] || { echo "missing $OUT/$f"; exit 1; }
done
grep -q "Recall \[%\]" "$OUT/report.md"
grep -q "MOZARD" "$OUT/report.md"
grep -q "VIZARD" "$OUT/report.md"
# The localizer's state changes are in the log file, not on the console; the console ends with
# the report's files.
grep -Eq "localizer [0-9.]+: [a-z_]+ -> [a-z_]+: " "$OUT/demo.log" || { echo "no state change in demo.log"; exit 1; }
if grep -Eq "localizer [0-9.]+: [a-z_]+ -> [a-z_]+: |\[info\]|^info: " "$OUT.console"; then
  echo "info log lines on the console"; exit 1
fi
grep -q "^report: $OUT/report.html" "$OUT.console"
grep -q "^log:    $OUT/demo.log" "$OUT.console"
! grep -q $'\033' "$OUT.console" || { echo "escape sequences without a terminal"; exit 1; }
python3 - "$OUT/report.json" "$OUT.console" "$OUT/report.html" <<'PY'
import html.parser, json, re, sys
runs = json.load(open(sys.argv[1]))["runs"]
assert runs, "no runs"
by = {(r["system"], r["map"], r["session"]): r for r in runs}
for (system, m, s), r in by.items():
    rec = r["eval"]["recall"]
    assert 0.0 <= rec <= 1.0 + 1e-9, (system, m, s, rec)
    if system == "MOZARD":
        v = by[("VIZARD", m, s)]["eval"]["recall"]
        assert rec + 1e-9 >= v - 0.02, f"MOZARD recall {rec} below VIZARD {v} on {m} {s}"
    if system.startswith("MOZARD+"):  # with the LiDAR plugins (poles): not worse than MOZARD
        v = by[("MOZARD", m, s)]["eval"]["recall"]
        assert rec + 1e-9 >= v - 0.02, f"{system} recall {rec} below MOZARD {v} on {m} {s}"
        assert "along_m" in r["eval"], "no along-track error"
    for l in r["lost"]:
        assert l["length_m"] >= 1.0 and l["frames"] >= 0, l

# Without a terminal: one line per finished run, numbered.
lines = [l for l in open(sys.argv[2]) if re.match(r"^\[ *\d+/\d+\] (MOZARD|VIZARD)\S* ", l)]
assert len(lines) == len(runs), f"{len(lines)} run lines on the console for {len(runs)} runs"

# report.html: every table row has its header's cells; Table I holds the JSON's recall.
class Tables(html.parser.HTMLParser):
    def __init__(self):
        super().__init__()
        self.tables, self.cell, self.span = [], None, None
    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "table": self.tables.append({"id": a.get("id"), "rows": []})
        elif tag == "tr": self.tables[-1]["rows"].append([])
        elif tag in ("td", "th"):
            self.cell = {"attrs": a, "text": "", "spans": {}}
            self.tables[-1]["rows"][-1].append(self.cell)
        elif tag == "span" and self.cell is not None: self.span = a.get("class")
    def handle_endtag(self, tag):
        if tag in ("td", "th"): self.cell = None
        if tag == "span": self.span = None
    def handle_data(self, data):
        if self.cell is None: return
        self.cell["text"] += data
        if self.span: self.cell["spans"][self.span] = self.cell["spans"].get(self.span, "") + data
page = open(sys.argv[3]).read()
assert page.count("<svg") >= 3, "plots not inline"
p = Tables(); p.feed(page)
ids = [t["id"] for t in p.tables]
for want in ("table1-recall", "modality", "along", "runtime", "lost-summary", "lost"):
    assert want in ids, f"no table {want} in report.html"
for t in p.tables:
    width = lambda row: sum(int(c["attrs"].get("colspan", 1)) for c in row)
    assert all(width(r) == width(t["rows"][0]) for r in t["rows"]), f"ragged table {t['id']}"
table1 = next(t for t in p.tables if t["id"] == "table1-recall")
seen = 0
for row in table1["rows"][1:]:
    for c in row:
        if "data-map" not in c["attrs"]: continue
        for system in ("MOZARD", "VIZARD"):
            r = by[(system, c["attrs"]["data-map"], c["attrs"]["data-session"])]
            assert c["spans"][system.lower()] == f"{system} {100 * r['eval']['recall']:.2f}", (c, r["eval"]["recall"])
            seen += 1
table1_runs = sum(1 for k in by if k[0] in ("MOZARD", "VIZARD"))  # the LiDAR system: in report.md
assert seen == table1_runs, f"Table I shows {seen} of {table1_runs} runs"
print("demo report ok:", len(runs), "runs")
PY
