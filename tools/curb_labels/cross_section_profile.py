#!/usr/bin/env python3
"""Usage: cross_section_profile.py SCAN.{bin,txt} L|R X1,X2,... Cross-section profiles of a scan for curb labelling: per x slab (1 m), the lowest z per 0.1 m of y,
in cm above the slab's road level (median z of |y| < 1.5 m); '..' = no point, '##' = > 60 cm."""
import struct, sys, math
path = sys.argv[1]; side = sys.argv[2]  # L or R
xs = [float(v) for v in sys.argv[3].split(',')]
ylo, yhi = (0.0, 12.0) if side == 'L' else (-12.0, 0.0)
pts = []
if path.endswith('.bin'):
    data = open(path, 'rb').read()
    pts = [struct.unpack_from('<3f', data, i) for i in range(0, len(data), 16)]
else:
    pts = [tuple(map(float, l.split()[:3])) for l in open(path)]
for x0 in xs:
    sl = [(y, z) for x, y, z in pts if x0 <= x < x0 + 1.0]
    road = sorted(z for y, z in sl if abs(y) < 1.5)
    ref = road[len(road) // 2] if road else -1.73
    nb = int(round((yhi - ylo) / 0.1))
    b = [None] * nb
    for y, z in sl:
        k = int((y - ylo) / 0.1)
        if 0 <= k < nb and (b[k] is None or z < b[k]): b[k] = z
    cells = []
    for k in range(nb):
        if b[k] is None: cells.append('..')
        else:
            h = int(round((b[k] - ref) * 100))
            cells.append('##' if h > 60 else ('-9' if h < -9 else '%2d' % h))
    if side == 'R': cells = cells[::-1]; start = 0.0; step = -0.1
    else: start = ylo; step = 0.1
    # print in groups of 10 bins (1 m) with the y of each group's start
    groups = ['%+.0f:' % (start + step * 10 * g) + ' '.join(cells[10 * g:10 * g + 10]) for g in range(nb // 10)]
    print('x=%5.1f ' % x0 + ' | '.join(groups))
