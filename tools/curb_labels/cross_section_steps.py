#!/usr/bin/env python3
"""Labelling aid (usage: cross_section_steps.py SCAN.{bin,txt} L|R X_FROM X_TO [DX]): per 1 m slab of x, the lateral positions where the lowest-point profile (0.1 m bins of y)
rises by >= 5 cm within 0.3 m going outward from the car (road -> pavement), with the rise in cm and
the level of the outer side (cm above the slab's road level)."""
import struct, sys
path = sys.argv[1]; side = sys.argv[2]
x_from, x_to = float(sys.argv[3]), float(sys.argv[4])
dx = float(sys.argv[5]) if len(sys.argv) > 5 else 1.0
if path.endswith('.bin'):
    data = open(path, 'rb').read()
    pts = [struct.unpack_from('<3f', data, i) for i in range(0, len(data), 16)]
else:
    pts = [tuple(map(float, l.split()[:3])) for l in open(path)]
sgn = 1 if side == 'L' else -1
x0 = x_from
while x0 < x_to:
    sl = [(sgn * y, z) for x, y, z in pts if x0 <= x < x0 + dx and 0 <= sgn * y < 14]
    road = sorted(z for u, z in sl if u < 1.5)
    ref = road[len(road) // 2] if road else None
    b = [None] * 140
    for u, z in sl:
        k = int(u / 0.1)
        if b[k] is None or z < b[k]: b[k] = z
    out = []
    k = 0
    while k < 137:
        if b[k] is not None:
            for w in (1, 2, 3):
                if b[k + w] is not None and 0.05 <= b[k + w] - b[k] <= 0.35:
                    # outer side must stay up for 0.3 m (not a single spike)
                    nxt = [b[k + w + j] for j in (1, 2, 3) if k + w + j < 140 and b[k + w + j] is not None]
                    if nxt and min(nxt) - b[k] >= 0.04:
                        lvl = '' if ref is None else '@%d' % round((b[k + w] - ref) * 100)
                        out.append('%.2f(%d%s)' % (sgn * (k + 0.5 + w / 2) * 0.1, round((b[k + w] - b[k]) * 100), lvl))
                        k += w
                        break
        k += 1
    print('x=%6.1f  n=%4d  ' % (x0, len(sl)) + ' '.join(out))
    x0 += dx
