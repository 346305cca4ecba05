#!/usr/bin/env python3
"""Labelling check (usage: project_to_camera.py FRAME OUT.png "x0:y0,x1:y1,...@z@rrggbb" ...): draws polylines (Velodyne frame, at road height) into the raw camera image
image_00 of the same frame (calib_velo_to_cam R,T; K_00, D_00 of calib_cam_to_cam)."""
import struct, sys, zlib, math
import os
D = os.environ.get('KITTI_RAW', os.path.join(os.path.dirname(os.path.abspath(__file__)), '../../../shared/data/kitti-raw-2011-09-26-part1'))
def read_png(path):
    data = open(path, 'rb').read(); pos = 8; idat = b''
    while pos < len(data):
        n, t = struct.unpack('>I4s', data[pos:pos + 8]); body = data[pos + 8:pos + 8 + n]
        if t == b'IHDR': W, H, depth, ctype = struct.unpack('>IIBB', body[:10])
        if t == b'IDAT': idat += body
        pos += 12 + n
    assert depth == 8 and ctype == 0, (depth, ctype)
    raw = zlib.decompress(idat); img = []; prev = bytearray(W); stride = W + 1
    for r in range(H):
        f = raw[r * stride]; line = bytearray(raw[r * stride + 1:(r + 1) * stride])
        for i in range(W):
            a = line[i - 1] if i else 0; b = prev[i]; c = prev[i - 1] if i else 0
            if f == 1: line[i] = (line[i] + a) & 255
            elif f == 2: line[i] = (line[i] + b) & 255
            elif f == 3: line[i] = (line[i] + (a + b) // 2) & 255
            elif f == 4:
                p = a + b - c; pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                line[i] = (line[i] + (a if pa <= pb and pa <= pc else (b if pb <= pc else c))) & 255
        img.append(line); prev = line
    return W, H, img
def calib(path):
    out = {}
    for l in open(path):
        k, _, v = l.partition(':')
        try: out[k] = [float(x) for x in v.split()]
        except ValueError: pass
    return out
cv = calib(D + '/calib/calib_velo_to_cam.txt'); cc = calib(D + '/calib/calib_cam_to_cam.txt')
R = cv['R']; T = cv['T']; K = cc['K_00']; Dd = cc['D_00']
def project(p):
    x = R[0]*p[0] + R[1]*p[1] + R[2]*p[2] + T[0]; y = R[3]*p[0] + R[4]*p[1] + R[5]*p[2] + T[1]; z = R[6]*p[0] + R[7]*p[1] + R[8]*p[2] + T[2]
    if z < 1: return None
    u, v = x / z, y / z; r2 = u*u + v*v; k1, k2, p1, p2, k3 = Dd
    rad = 1 + k1*r2 + k2*r2*r2 + k3*r2**3
    ud = u*rad + 2*p1*u*v + p2*(r2 + 2*u*u); vd = v*rad + p1*(r2 + 2*v*v) + 2*p2*u*v
    return K[0]*ud + K[2], K[4]*vd + K[5]
frame = sys.argv[1]; out = sys.argv[2]; lines = sys.argv[3:]   # each "x0:y0,x1:y1,...@z@colour"
W, H, g = read_png('%s/image_00/data/%s.png' % (D, frame))
img = bytearray(W * H * 3)
for r in range(H):
    for c in range(W): img[3*(r*W+c):3*(r*W+c)+3] = bytes((g[r][c],) * 3)
for spec in lines:
    pts, z, col = spec.split('@'); z = float(z); col = bytes.fromhex(col)
    vs = [tuple(map(float, q.split(':'))) for q in pts.split(',')]
    for (x0, y0), (x1, y1) in zip(vs, vs[1:]):
        n = int(math.hypot(x1 - x0, y1 - y0) / 0.02) + 1
        for k in range(n + 1):
            t = k / n; q = project((x0 + t*(x1 - x0), y0 + t*(y1 - y0), z))
            if q and 0 <= q[0] < W - 1 and 0 <= q[1] < H - 1:
                for du in (0, 1):
                    for dv in (0, 1):
                        i = 3*((int(q[1]) + dv)*W + int(q[0]) + du); img[i:i+3] = col
raw = b''.join(b'\x00' + bytes(img[3*W*r:3*W*(r+1)]) for r in range(H))
def chunk(t, d): return struct.pack('>I', len(d)) + t + d + struct.pack('>I', zlib.crc32(t + d) & 0xffffffff)
open(out, 'wb').write(b'\x89PNG\r\n\x1a\n' + chunk(b'IHDR', struct.pack('>IIBBBBB', W, H, 8, 2, 0, 0, 0)) + chunk(b'IDAT', zlib.compress(raw, 6)) + chunk(b'IEND', b''))
