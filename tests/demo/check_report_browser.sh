#!/usr/bin/env bash
# Opens the quick demo's report.html (the output of the demo_quick test) in headless Chromium, as a
# person would: every plot (inline <svg>, any <img>) must be loaded and laid out with a non-zero
# size, and neither a plot nor a table may overflow the page (1280 px wide). Writes a screenshot of the whole page.
#   check_report_browser.sh OUT SCREENSHOT.png
# Exits 77 (ctest: skipped) when Chromium is not installed (scripts/setup.sh installs it).
set -euo pipefail
OUT=$1
SHOT=$2
CHROMIUM=${CHROMIUM:-$(command -v chromium || command -v chromium-browser || true)}
if [ -z "$CHROMIUM" ]; then
  echo "SKIPPED: chromium is not installed (Debian package 'chromium'; scripts/setup.sh installs it)"
  exit 77
fi
[ -s "$OUT/report.html" ] || { echo "no $OUT/report.html (the demo_quick test writes it)"; exit 1; }

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# Chromium runs as root in CI (no sandbox then), with a profile of its own, offline.
chromium() {
  timeout 120 "$CHROMIUM" --headless --no-sandbox --disable-gpu --user-data-dir="$work/profile" \
    --no-first-run --disable-extensions --disable-background-networking --disable-component-update \
    --disable-sync --no-proxy-server --hide-scrollbars "$@" 2> "$work/chromium.err"
}

# A copy of the report beside it (the same relative paths) with a script that, once the page has
# loaded, measures every plot and writes the result into the page, which --dump-dom prints.
page="$OUT/.report-browser-check.html"
python3 - "$OUT/report.html" "$page" <<'PY'
import sys
html = open(sys.argv[1]).read()
probe = """<script>
window.addEventListener('load', () => {
  const box = e => { const r = e.getBoundingClientRect(); return {w: r.width, h: r.height, right: r.right}; };
  const out = {
    page_width: document.documentElement.clientWidth,
    page_height: document.documentElement.scrollHeight,
    svgs: [...document.querySelectorAll('svg')].map(s => Object.assign(box(s), {
      title: (s.closest('figure') && s.closest('figure').querySelector('figcaption') || {}).textContent || '',
      elements: s.querySelectorAll('*').length})),
    imgs: [...document.querySelectorAll('img')].map(i => Object.assign(box(i), {
      src: i.getAttribute('src'), complete: i.complete, natural: i.naturalWidth})),
    figures: document.querySelectorAll('figure').length,
    tables: [...document.querySelectorAll('table')].map(t => Object.assign(box(t), {id: t.id})),
  };
  const pre = document.createElement('pre');
  pre.id = 'mozard-browser-check';
  pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
});
</script>"""
assert "</body>" in html, "report.html has no </body>"
open(sys.argv[2], "w").write(html.replace("</body>", probe + "\n</body>"))
PY
chromium --window-size=1280,900 --virtual-time-budget=10000 --dump-dom "file://$(realpath "$page")" > "$work/dom.html" ||
  { cat "$work/chromium.err"; echo "chromium failed on $page"; exit 1; }
rm -f "$page"

height=$(python3 - "$work/dom.html" <<'PY'
import html, json, re, sys
m = re.search(r'<pre id="mozard-browser-check">(.*?)</pre>', open(sys.argv[1]).read(), re.S)
assert m, "the page's check script did not run (no result in the DOM)"
r = json.loads(html.unescape(m.group(1)))
svgs, imgs = r["svgs"], r["imgs"]
assert r["figures"] >= 4, f"{r['figures']} figures in report.html, expected the trajectory, error and recall plots"
assert len(svgs) >= r["figures"], f"{len(svgs)} svg for {r['figures']} figures"
for s in svgs:
    assert s["w"] > 100 and s["h"] > 100, f"plot '{s['title']}' laid out at {s['w']}x{s['h']} px"
    assert s["elements"] > 10, f"plot '{s['title']}' is empty ({s['elements']} elements)"
    assert s["right"] <= r["page_width"] + 1, f"plot '{s['title']}' overflows the page ({s['right']} > {r['page_width']} px)"
for i in imgs:
    assert i["complete"] and i["natural"] > 0 and i["w"] > 0 and i["h"] > 0, f"image {i['src']} did not load: {i}"
tables = r["tables"]
assert len(tables) >= 5, f"{len(tables)} tables"
for t in tables:
    assert t["right"] <= r["page_width"] + 1, f"table '{t['id']}' overflows the page ({t['right']} > {r['page_width']} px)"
print(f"report.html in Chromium: {len(svgs)} plots, {len(imgs)} images, {len(tables)} tables, "
      f"page {r['page_width']}x{r['page_height']} px", file=sys.stderr)
for s in svgs:
    print(f"  {s['w']:.0f}x{s['h']:.0f} px  {s['title']}", file=sys.stderr)
print(min(int(r["page_height"]), 16000))
PY
)

chromium --window-size=1280,"$height" --virtual-time-budget=10000 --screenshot="$SHOT" \
  "file://$(realpath "$OUT/report.html")" > /dev/null ||
  { cat "$work/chromium.err"; echo "chromium could not take the screenshot"; exit 1; }
python3 - "$SHOT" <<'PY'
import struct, sys
data = open(sys.argv[1], "rb").read()
assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{sys.argv[1]} is not a PNG"
w, h = struct.unpack(">II", data[16:24])
assert w >= 1000 and h >= 900 and len(data) > 20000, f"screenshot {w}x{h}, {len(data)} bytes"
print(f"screenshot: {sys.argv[1]} ({w}x{h} px, {len(data) // 1024} KiB)")
PY
