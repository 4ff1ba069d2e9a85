#!/usr/bin/env python3
"""Independent check of `velopace ride corners` (docs/corners.md), written
from the documents only.

A ride is read and cleaned as docs/rides.md says: samples with a time, in
time order, samples sharing a timestamp merged (each field the mean of
those that have it), a missing position linear in time between the nearest
samples that have one (level with the nearest at the ends), distance the
file's (a missing one linear in time) or else great-circle along the
positions, speed the file's or else the change of distance between the
neighbouring samples over their time. The positions then go through the
course pipeline of docs/model.md ("Courses"): haversine distance on a
sphere of radius 6 371 008.8 m, points closer than 1 mm to the previous
kept one dropped, n = round(D / 10 m) equal steps by linear interpolation;
at each node the change of initial great-circle bearing between the chords
from 20 m behind to the node and from the node to 20 m ahead (two steps
each way; no bend within two steps of an end; R = 20 m / |dpsi|), and,
where every recorded piece of track reaching within half a step plus 10 m
of the node is at most 10 m long, the 10 m window (R = 10 m / |dpsi|) on
the recorded track at ceil(step) + 1 evenly spaced points from
half a step behind the node to half a step ahead; the node's radius is the
smallest; wider than 500 m is straight. Then docs/corners.md: an apex turns
by at least 45 deg over the 20 m window and no node within 25 m turns more
(of equal turns the first); its radius is the smallest node radius within
20 m, its speed the lowest recorded speed within 25 m (along the track from
the positions); a bend with a speed under 1 m/s there, or a gap over 10 s
between consecutive samples there, is left out; the limit is the
median of speed^2 / radius.

Usage: python3 corner_check.py FILE...   (.fit needs `pip install fitparse`; .gpx, .tcx; each may be gzipped)
"""
import bisect
import gzip
import io
import math
import statistics
import sys
import xml.etree.ElementTree as ET
from datetime import datetime, timezone

R_EARTH, STEP_M, WIDE_M, WIN_M, TIGHT_M = 6371008.8, 10.0, 20.0, 10.0, 10.0
SHARP_DEG, APEX_M, RADIUS_M, SPEED_M, STOP_MPS, PAUSE_S, STRAIGHT_M = 45.0, 25.0, 20.0, 25.0, 1.0, 10.0, 500.0


def raw_bytes(path):
    data = open(path, 'rb').read()
    return gzip.decompress(data) if data[:2] == b'\x1f\x8b' else data


def iso(text):
    t = datetime.fromisoformat(text.strip().replace('Z', '+00:00'))
    return (t if t.tzinfo else t.replace(tzinfo=timezone.utc)).timestamp()


def local(tag):
    return tag.rsplit('}', 1)[-1]


def read_fit(data):
    import fitparse
    out = []
    for m in fitparse.FitFile(io.BytesIO(data)).get_messages('record'):
        v = m.get_values()
        if v.get('timestamp') is None:
            continue
        lat, lon = v.get('position_lat'), v.get('position_long')
        ok = lat is not None and lon is not None
        out.append({'t': v['timestamp'].replace(tzinfo=timezone.utc).timestamp(),
                    'lat': lat * 180 / 2**31 if ok else None, 'lon': lon * 180 / 2**31 if ok else None,
                    'dist': v.get('distance'), 'speed': v.get('enhanced_speed', v.get('speed'))})
    return out


def child_text(el, name):
    return next((c.text for c in el.iter() if local(c.tag) == name and c.text), None)


def read_xml(data):
    """GPX trkpt or TCX Trackpoint elements, matched by local name."""
    out = []
    for p in ET.fromstring(data).iter():
        kind = local(p.tag)
        if kind not in ('trkpt', 'Trackpoint'):
            continue
        t = child_text(p, 'time' if kind == 'trkpt' else 'Time')
        if t is None:
            continue
        if kind == 'trkpt':
            lat, lon, dist = p.get('lat'), p.get('lon'), None
        else:
            lat, lon, dist = child_text(p, 'LatitudeDegrees'), child_text(p, 'LongitudeDegrees'), child_text(p, 'DistanceMeters')
        speed = child_text(p, 'speed' if kind == 'trkpt' else 'Speed')
        f = lambda x: None if x is None else float(x)
        out.append({'t': iso(t), 'lat': f(lat), 'lon': f(lon), 'dist': f(dist), 'speed': f(speed)})
    return out


def hav(a, b):
    p1, p2 = math.radians(a[0]), math.radians(b[0])
    h = math.sin((p2 - p1) / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(math.radians(b[1] - a[1]) / 2) ** 2
    return 2 * R_EARTH * math.asin(min(1.0, math.sqrt(h)))


def bearing(a, b):
    p1, p2, dl = math.radians(a[0]), math.radians(b[0]), math.radians(b[1] - a[1])
    return math.atan2(math.sin(dl) * math.cos(p2), math.cos(p1) * math.sin(p2) - math.sin(p1) * math.cos(p2) * math.cos(dl))


def fill_in_time(rows, keys):
    """A missing field linear in time between the nearest samples that have it, level at the ends."""
    have = [k for k, r in enumerate(rows) if r[keys[0]] is not None]
    if not have:
        return
    for k, r in enumerate(rows):
        if r[keys[0]] is not None:
            continue
        i = bisect.bisect(have, k)
        a, b = have[max(i - 1, 0)], have[min(i, len(have) - 1)]
        w = 0.0 if a == b else (r['t'] - rows[a]['t']) / (rows[b]['t'] - rows[a]['t'])
        for key in keys:
            r[key] = rows[a][key] + w * (rows[b][key] - rows[a][key])


def cleaned(samples):
    samples.sort(key=lambda s: s['t'])
    groups = []
    for s in samples:
        if groups and groups[-1][0]['t'] == s['t']:
            groups[-1].append(s)
        else:
            groups.append([s])
    rows = []
    for g in groups:
        row = {'t': g[0]['t']}
        for key in ('lat', 'lon', 'dist', 'speed'):
            vals = [x[key] for x in g if x[key] is not None]
            row[key] = sum(vals) / len(vals) if vals else None
        rows.append(row)
    fill_in_time(rows, ('lat', 'lon'))
    if any(r['dist'] is not None for r in rows):
        fill_in_time(rows, ('dist',))
    else:
        d = 0.0
        for k, r in enumerate(rows):
            d += hav((rows[k - 1]['lat'], rows[k - 1]['lon']), (r['lat'], r['lon'])) if k else 0.0
            r['dist'] = d
    n = len(rows)
    for k, r in enumerate(rows):
        if r['speed'] is None:
            a, b = rows[max(k - 1, 0)], rows[min(k + 1, n - 1)]
            r['speed'] = (b['dist'] - a['dist']) / (b['t'] - a['t']) if b['t'] > a['t'] else None
    return rows


class Line:
    """A polyline by distance along it; positions interpolated linearly in lat/lon."""
    def __init__(self, cum, pts):
        self.cum, self.pts = cum, pts

    def at(self, s):
        s = min(max(s, 0.0), self.cum[-1])
        j = min(max(bisect.bisect_right(self.cum, s) - 1, 0), len(self.cum) - 2)
        w = (s - self.cum[j]) / (self.cum[j + 1] - self.cum[j])
        a, b = self.pts[j], self.pts[j + 1]
        return (a[0] + w * (b[0] - a[0]), a[1] + w * (b[1] - a[1]))


def turn_abc(a, b, c):
    """|change of bearing| (rad) between the chords a -> b and b -> c."""
    if hav(a, b) < 1e-3 or hav(b, c) < 1e-3:
        return 0.0
    d = bearing(b, c) - bearing(a, b)
    return abs((d + math.pi) % (2 * math.pi) - math.pi)


def turn(line, s, half):
    return turn_abc(line.at(s - half), line.at(s), line.at(s + half))


def radius(half, dpsi):
    r = half / dpsi if dpsi > 0 else math.inf
    return math.inf if r > STRAIGHT_M else r


def pipeline(pos):
    """Course pipeline on positions: (distance of every input point along the track,
    node distances, node turns in degrees over the 20 m window, node radii)."""
    kept, cum, along = [pos[0]], [0.0], [0.0]
    for p in pos[1:]:
        d = hav(kept[-1], p)
        if d >= 1e-3:
            kept.append(p)
            cum.append(cum[-1] + d)
        along.append(cum[-1])
    raw = Line(cum, kept)
    n = max(1, round(cum[-1] / STEP_M))
    step = cum[-1] / n
    s_nodes = [i * step for i in range(n)] + [cum[-1]]
    nodes = [raw.at(s) for s in s_nodes]
    w = round(WIDE_M / step)  # 20 m behind and ahead: two of the (nominally 10 m) steps
    turns, radii = [], []
    for i, s in enumerate(s_nodes):
        # No chords (so no bend) where the track does not reach 20 m behind or ahead.
        dpsi = turn_abc(nodes[i - w], nodes[i], nodes[i + w]) if w <= i <= n - w else 0.0
        r = radius(WIDE_M, dpsi)
        lo, hi = s - step / 2 - TIGHT_M, s + step / 2 + TIGHT_M
        j0, j1 = max(bisect.bisect_left(cum, lo) - 1, 0), min(bisect.bisect_right(cum, hi), len(cum) - 1)
        if all(cum[j + 1] - cum[j] <= TIGHT_M for j in range(j0, j1)):
            m = math.ceil(step)
            for k in range(m + 1):
                r = min(r, radius(WIN_M, turn(raw, s - step / 2 + k * step / m, WIN_M)))
        turns.append(math.degrees(dpsi))
        radii.append(r)
    return along, s_nodes, turns, radii


def corners(rows):
    """[(turn deg, radius m, min speed m/s)] of the bends used, and how many were left out."""
    along, s_nodes, turns, radii = pipeline([(r['lat'], r['lon']) for r in rows])
    used, left_out = [], 0
    for i, s in enumerate(s_nodes):
        if turns[i] < SHARP_DEG:
            continue
        near = [k for k in range(len(s_nodes)) if abs(s_nodes[k] - s) <= APEX_M and k != i]
        if any(turns[k] > turns[i] or (turns[k] == turns[i] and k < i) for k in near):
            continue
        r = min(radii[k] for k in range(len(s_nodes)) if abs(s_nodes[k] - s) <= RADIUS_M)
        speeds = [rows[k]['speed'] for k, d in enumerate(along) if abs(d - s) <= SPEED_M and rows[k]['speed'] is not None]
        # "There" = the samples within 25 m of the apex: a gap over 10 s between two consecutive ones.
        paused = any(rows[k + 1]['t'] - rows[k]['t'] > PAUSE_S and abs(along[k] - s) <= SPEED_M and abs(along[k + 1] - s) <= SPEED_M
                     for k in range(len(rows) - 1))
        if paused or not speeds or min(speeds) < STOP_MPS:
            left_out += 1
        else:
            used.append((turns[i], r, min(speeds)))
    return used, left_out


def main(paths):
    bends = []
    for path in paths:
        data = raw_bytes(path)
        rows = cleaned(read_xml(data) if data.lstrip()[:1] == b'<' else read_fit(data))
        if not rows or rows[0]['lat'] is None:
            print(f"{path.split('/')[-1]}: no positions")
            continue
        used, left_out = corners(rows)
        print(f"{path.split('/')[-1]}: bends used {len(used)} left out {left_out}")
        bends += used
    a_lat = statistics.median(v * v / r for _, r, v in bends)
    print(f"total bends {len(bends)} median lateral acceleration {a_lat:.4f} m/s^2")
    for lo, hi in ((45, 90), (90, 135), (135, 180.0001)):
        c = [(r, v) for t, r, v in bends if lo <= t < hi]
        if c:
            print(f"{lo}-{int(hi)} deg: bends {len(c)} median radius {statistics.median(r for r, _ in c):.4f} m "
                  f"median speed {statistics.median(v for _, v in c):.4f} m/s "
                  f"median model speed {statistics.median(math.sqrt(r * a_lat) for r, _ in c):.4f} m/s")


if __name__ == '__main__':
    main(sys.argv[1:])
