#!/usr/bin/env python3
"""Independent check of velopace's course pipeline (docs/model.md), written from the
README's description only: great-circle distance of the raw points, raw
ascent, and the ascent after resampling into n = round(D/10) equal steps and
Gaussian smoothing (sigma 50 m, truncated at 3 sigma, renormalised at the
ends). Files may be gzip-compressed; a point without elevation (at most a
tenth of them) takes it linearly in distance between the nearest points on
either side that have one, or level with the nearest where only one side
has. Prints the figures that tests/courses.rs asserts.

Usage: python3 course_check.py FILE...   (needs `pip install fitparse` for .fit)
"""
import gzip
import io
import math
import sys
import xml.etree.ElementTree as ET

R = 6371008.8


def hav(a, b):
    p1, p2 = math.radians(a[0]), math.radians(b[0])
    dl = math.radians(b[1] - a[1])
    h = math.sin((p2 - p1) / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * R * math.asin(min(1.0, math.sqrt(h)))


def raw_bytes(path):
    data = open(path, 'rb').read()
    return gzip.decompress(data) if data[:2] == b'\x1f\x8b' else data


def gpx_points(path):
    root = ET.parse(io.BytesIO(raw_bytes(path))).getroot()
    ns = root.tag.split('}')[0] + '}'
    pts = root.iter(ns + 'trkpt')
    out = []
    for p in pts:
        ele = p.find(ns + 'ele')
        out.append((float(p.get('lat')), float(p.get('lon')), None if ele is None else float(ele.text)))
    return out


def fit_points(path):
    import fitparse
    out = []
    for rec in fitparse.FitFile(raw_bytes(path)).get_messages('record'):
        v = rec.get_values()
        lat, lon = v.get('position_lat'), v.get('position_long')
        ele = v.get('enhanced_altitude', v.get('altitude'))
        if lat is None or lon is None:
            continue
        out.append((lat * 180 / 2**31, lon * 180 / 2**31, ele))
    return out


def filled(pts):
    """Missing elevations filled in (see the module docstring); and how many."""
    missing = [i for i, p in enumerate(pts) if p[2] is None]
    if not missing:
        return pts, 0
    assert len(missing) <= 0.1 * len(pts), "too many points without elevation"
    along = [0.0]
    for a, b in zip(pts, pts[1:]):
        along.append(along[-1] + hav(a, b))
    known = [i for i, p in enumerate(pts) if p[2] is not None]
    out = []
    for i, p in enumerate(pts):
        if p[2] is not None:
            out.append(p)
            continue
        before = [k for k in known if k < i]
        after = [k for k in known if k > i]
        if before and after and along[after[0]] > along[before[-1]]:
            a, b = before[-1], after[0]
            w = (along[i] - along[a]) / (along[b] - along[a])
            ele = pts[a][2] + w * (pts[b][2] - pts[a][2])
        else:
            ele = pts[before[-1]][2] if before else pts[after[0]][2]
        out.append((p[0], p[1], ele))
    return out, len(missing)


def track(pts):
    """Drop repeated points; cumulative great-circle distance of the rest."""
    kept, cum = [pts[0]], [0.0]
    for p in pts[1:]:
        d = hav(kept[-1], p)
        if d > 1e-3:
            kept.append(p)
            cum.append(cum[-1] + d)
    return kept, cum


def smoothed_profile(cum, ele, step_m=10.0, sigma=50.0):
    """Resample into n = round(D/step_m) equal steps, Gaussian smoothing,
    gradient clipped to ±30 %. Returns (step, [(j, t)], smoothed elevations,
    grades): point i lies at fraction t between raw points j and j+1."""
    dist = cum[-1]
    n = max(1, round(dist / step_m))
    step = dist / n
    res, where, j = [], [], 0
    for i in range(n + 1):
        s = dist if i == n else i * step
        while j + 2 < len(cum) and cum[j + 1] < s:
            j += 1
        t = min(1.0, max(0.0, (s - cum[j]) / (cum[j + 1] - cum[j])))
        res.append(ele[j] + t * (ele[j + 1] - ele[j]))
        where.append((j, t))
    half = max(1, math.ceil(3 * sigma / step))
    w = [math.exp(-0.5 * (k * step / sigma) ** 2) for k in range(half + 1)]
    sm = []
    for i in range(len(res)):
        lo, hi = max(0, i - half), min(len(res) - 1, i + half)
        num = sum(w[abs(i - k)] * res[k] for k in range(lo, hi + 1))
        den = sum(w[abs(i - k)] for k in range(lo, hi + 1))
        sm.append(num / den)
    grades = [max(-0.3, min(0.3, (b - a) / step)) for a, b in zip(sm, sm[1:])]
    return step, where, sm, grades


def check(path):
    name = path[:-3] if path.endswith('.gz') else path
    pts, missing = filled(gpx_points(path) if name.endswith('.gpx') else fit_points(path))
    kept, cum = track(pts)
    dist = cum[-1]
    ele = [p[2] for p in kept]
    raw = sum(max(0.0, b - a) for a, b in zip(ele, ele[1:]))
    step, _, _, grades = smoothed_profile(cum, ele)
    asc = sum(g * step for g in grades if g > 0)
    print(f"{path}: points {len(pts)} filled {missing} kept {len(kept)} distance_m {dist:.3f} raw_ascent_m {raw:.3f} ascent_m {asc:.3f}")


if __name__ == '__main__':
    for f in sys.argv[1:]:
        check(f)
