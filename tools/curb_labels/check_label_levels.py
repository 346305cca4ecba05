#!/usr/bin/env python3
"""Labelling check (usage: check_label_levels.py LABELS.csv DATA_DIR [SCAN_SUBSTRING]): for every
vertex of the raw-drive labels, the cross-section rise it was taken from (1 m slab centred on the
vertex's x, or on the middle of a 1 m polyline made from one slab; lowest z per 0.1 m of y, as
cross_section_steps.py) and the level of its low and high side in cm above the road (the 20th
percentile of z within 2 m of the slab centre, |y| < 2.5 m and more than 3.5 m from the sensor,
within 4 m when that holds fewer than 50 points: the HDL-64's lowest beam meets the road 3.7 m
from it, so nearer points are the car's own body or objects, not road). A vertex whose low side is more than 15 cm above the road (the rise is on a
parked car or a wall: the curb is hidden there) or whose slab has no rise within 0.1 m of it is
not evidence of a curb in the scan; such vertices are listed with 'NOT A CURB RISE'.
With --fix, prints the label rows without those vertices instead (polylines re-split where the
remaining vertices are more than 4 m apart, a single vertex kept as a 1 m polyline across its
slab, as make_raw_labels.py does); other rows (KITTI 00) unchanged, comments kept."""
import struct, sys
from label_rows import polyline_rows
fix = '--fix' in sys.argv
args = [a for a in sys.argv[1:] if a != '--fix']
labels, data = args[0], args[1]
only = args[2] if len(args) > 2 else ''
rows = {}
for l in open(labels):
    if l.startswith('#') or l.startswith('scan,'): continue
    s, pid, side, x, y = l.strip().split(',')
    if only in s and s.endswith('.txt'): rows.setdefault(s, []).append((int(pid), side, float(x), float(y)))
def load(path):
    if path.endswith('.bin'):
        d = open(path, 'rb').read()
        return [struct.unpack_from('<3f', d, i) for i in range(0, len(d), 16)]
    return [tuple(map(float, l.split()[:3])) for l in open(path)]
def median(v): v = sorted(v); return v[len(v) // 2] if v else None
def percentile(v, q): v = sorted(v); return v[int(q * len(v))] if v else None
bad = set()
for s, verts in rows.items():
    pts = load(data + '/' + s)
    for n, (pid, side, xv, yv) in enumerate(verts):
        sgn = 1 if side == 'left' else -1
        poly = [v for v in verts if v[0] == pid]
        xc = xv
        # One slab (make_raw_labels.py: vertices at the slab's integer edges): its centre.
        if len(poly) == 2 and abs(poly[1][2] - poly[0][2] - 1.0) < 1e-6 and xv == round(xv):
            xc = 0.5 * (poly[0][2] + poly[1][2])
        x0 = xc - 0.5
        sl = [(sgn * y, z) for x, y, z in pts if x0 <= x < x0 + 1.0 and 0 <= sgn * y < 14]
        road = [z for x, y, z in pts if abs(x - xc) < 2.0 and abs(y) < 2.5 and x * x + y * y > 12.25]
        if len(road) < 50:
            road = [z for x, y, z in pts if abs(x - xc) < 4.0 and abs(y) < 2.5 and x * x + y * y > 12.25]
        ref = percentile(road, 0.2)
        b = [None] * 140
        for u, z in sl:
            k = int(u / 0.1)
            if b[k] is None or z < b[k]: b[k] = z
        best = None  # the rise nearest to the vertex (same rule as cross_section_steps.py)
        for k in range(137):
            if b[k] is None: continue
            for w in (1, 2, 3):
                if b[k + w] is not None and 0.05 <= b[k + w] - b[k] <= 0.35:
                    nxt = [b[k + w + j] for j in (1, 2, 3) if k + w + j < 140 and b[k + w + j] is not None]
                    if nxt and min(nxt) - b[k] >= 0.04:
                        u = (k + 0.5 + w / 2) * 0.1
                        if best is None or abs(u - sgn * yv) < abs(best[0] - sgn * yv):
                            best = (u, b[k], b[k + w])
                        break
        verdict = ''
        if best is None or abs(best[0] - sgn * yv) > 0.1:
            verdict = 'NOT A CURB RISE (no rise at the vertex)'
            bad.add((s, pid, xv))
            if fix: continue
            print('%s,%d,%s,%.1f,%.2f  %s' % (s.split('/')[-1], pid, side, xv, yv, verdict)); continue
        low = (best[1] - ref) * 100 if ref is not None else float('nan')
        high = (best[2] - ref) * 100 if ref is not None else float('nan')
        if ref is None or low > 15:
            verdict = 'NOT A CURB RISE (low side on an object)'
            bad.add((s, pid, xv))
        if fix: continue
        print('%s,%d,%s,%.1f,%.2f  rise %.0f cm, low %+.0f cm, high %+.0f cm  %s' % (
            s.split('/')[-1], pid, side, xv, yv, (best[2] - best[1]) * 100, low, high, verdict))
if fix:
    out, done = [], set()
    for l in open(labels):
        if l.startswith('#') or l.startswith('scan,'): out.append(l.rstrip('\n')); continue
        s, pid, side, x, y = l.strip().split(',')
        if s not in rows: out.append(l.rstrip('\n')); continue
        if (s, side) in done: continue
        done.add((s, side))
        # The vertices of this scan and side, as slab evidence (slab centre x, y).
        ev = []
        for p, sd, xv, yv in rows[s]:
            if sd != side or (s, p, xv) in bad: continue
            poly = [v for v in rows[s] if v[0] == p]
            if len(poly) == 2 and abs(poly[1][2] - poly[0][2] - 1.0) < 1e-6 and xv == round(xv):
                xv = 0.5 * (poly[0][2] + poly[1][2])
            if not ev or abs(ev[-1][0] - xv) > 1e-6: ev.append((xv, yv))
        out += polyline_rows(s, side, ev)
    print('\n'.join(out))
