"""Builds the raw-drive rows of plugins/curbstones/tests/data/curb_labels.csv (stdout) from the
outputs of cross_section_steps.py, s<frame><L|R>.txt in the current folder
(cross_section_steps.py SCAN.txt L -12 28 > s84L.txt). The curb chains below are the labeller's: per scan and side, the cross-section rises (steps.py) that lie
within 0.3 m of the curb chain the labeller drew and checked in the camera image; vertices at the
slab centres, polylines split where the evidence is more than 4 m apart."""
import re, sys
from label_rows import polyline_rows
chains = {  # frame: {side: [(x, y), ...]} (checked in image_00 with project.py)
 '66': {'L': [(-12, 3.15), (7, 3.15), (28, 3.3)], 'R': [(-12, -2.75), (4, -2.80), (28, -2.90)]},
 '73': {'L': [(-12, 2.9), (-3, 3.05), (28, 3.1)], 'R': [(-12, -2.8), (2, -3.0), (28, -3.1)]},
 '77': {'L': [(-12, 3.0), (-2, 3.1), (28, 3.0)], 'R': [(-12, -3.05), (28, -3.1)]},
 '84': {'L': [(-12, 2.95), (-6, 3.05), (5, 3.1), (28, 2.9)], 'R': [(-12, -3.05), (28, -3.0)]},
 '102': {'L': [(-12, 2.9), (16, 3.1), (28, 3.1)], 'R': [(-12, -3.15), (-4, -3.1), (28, -3.05)]},
 '59': {'L': [(-12, 3.2), (28, 3.2)], 'R': [(-12, -3.05), (28, -3.05)]},
 '70': {'L': [(-12, 3.3), (28, 3.3)], 'R': [(-12, -3.1), (28, -3.1)]},
 # added 2026-12-16 after the detector's tracking was developed (held out from it):
 '52': {'L': [(-12, 3.25), (28, 3.25)], 'R': [(-12, -3.2), (28, -3.2)]},
 '106': {'L': [(-12, 3.1), (28, 3.1)], 'R': [(-12, -3.1), (28, -3.1)]},
}
def chain_y(vs, x):
    for (x0, y0), (x1, y1) in zip(vs, vs[1:]):
        if x0 <= x <= x1: return y0 + (y1 - y0) * (x - x0) / (x1 - x0)
    return vs[-1][1]
rows = []
for f, sides in chains.items():
    scan = 'kitti-raw-2011-09-26-part1/velodyne_points/data/%010d.txt' % int(f)
    for s, vs in sides.items():
        ev = []
        for l in open('s%s%s.txt' % (f, s)):
            x0 = float(l.split('n=')[0][2:])
            hits = [float(m.group(1)) for m in re.finditer(r'(-?\d+\.\d+)\((\d+)(@-?\d+)?\)', l.split('n=')[1])]
            hits = [y for y in hits if abs(y - chain_y(vs, x0 + 0.5)) <= 0.3]
            if hits: ev.append((x0 + 0.5, min(hits, key=lambda y: abs(y - chain_y(vs, x0 + 0.5)))))
        rows += polyline_rows(scan, 'left' if s == 'L' else 'right', ev)
print('\n'.join(rows))
