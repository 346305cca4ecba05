"""The label rows of one scan side from its slab evidence (shared by make_raw_labels.py and
check_label_levels.py): evidence = [(slab centre x, y), ...]; polylines are split where
consecutive evidence is more than 4 m apart, a single slab becomes a 1 m polyline across it;
ids 1, 2, ... on the left and 101, 102, ... on the right."""


def polyline_rows(scan, side, evidence):
    pieces, cur = [], []
    for q in sorted(evidence):
        if cur and q[0] - cur[-1][0] > 4.0: pieces.append(cur); cur = []
        cur.append(q)
    if cur: pieces.append(cur)
    rows = []
    for k, piece in enumerate(pieces):
        if len(piece) == 1: piece = [(piece[0][0] - 0.5, piece[0][1]), (piece[0][0] + 0.5, piece[0][1])]
        pid = (1 if side == 'left' else 101) + k
        for x, y in piece: rows.append('%s,%d,%s,%.1f,%.2f' % (scan, pid, side, x, y))
    return rows
