#!/usr/bin/env python3
"""Writes the NP / peak-30 s request documents of tests/data/ipopt/:

- porec-12km-segments-{mean-max,peak-30s,np,w-prime,w-prime-30s,w-prime-mean,
  every-limit}.json: the first 12 000 m of the real GPS track
  tests/data/porec-70.3-bike.gpx as a segments course. The track is cut at
  12 000 m (great-circle distance, the last point interpolated) and put through course_check.py's pipeline — resampled into
  1200 steps of exactly 10 m, Gaussian elevation smoothing (sigma 50 m,
  renormalised at the ends), gradient clipped to ±30 % — one segment per
  step, its heading the initial great-circle bearing between the step's two
  resampled positions (positions interpolated linearly along the track like
  the elevation). Rider 78 kg, CdA 0.27; air 1.2 kg/m³, wind 3 m/s from 250°.
- ardennes-km20-32-segments-w-prime.json: km 20 to 32 of the recorded ride
  tests/data/ardennes-4078723797.gpx (−7 % to +11 %), cut at both ends the same
  way and put through the same pipeline, under CP 240 W, W′ 18 kJ and max
  450 W, with the rider, air and start of the Poreč requests.
- research-np.json, research-peak-30s.json: the research course of
  research-mean-bounds.json under NP / peak-30 s limits.

Usage: python3 tools/reference/make_ipopt_requests.py   (from the repository root)
"""
import json
import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import course_check as cc  # noqa: E402

OUT = 'tests/data/ipopt'
CUT_M = 12000.0


def bearing(a, b):
    p1, p2 = math.radians(a[0]), math.radians(b[0])
    dl = math.radians(b[1] - a[1])
    y = math.sin(dl) * math.cos(p2)
    x = math.cos(p1) * math.sin(p2) - math.sin(p1) * math.cos(p2) * math.cos(dl)
    return math.degrees(math.atan2(y, x)) % 360.0


def point_at(kept, cum, d):
    """The index of the first track point past distance d, and the point at d
    (position and elevation interpolated linearly in distance)."""
    j = next(i for i, c in enumerate(cum) if c > d)
    t = (d - cum[j - 1]) / (cum[j] - cum[j - 1])
    a, b = kept[j - 1], kept[j]
    return j, tuple(a[q] + t * (b[q] - a[q]) for q in range(3))


def porec_segments():
    kept, cum = cc.track(cc.gpx_points('tests/data/porec-70.3-bike.gpx'))
    j, last = point_at(kept, cum, CUT_M)
    return segments_of(kept[:j] + [last], cum[:j] + [CUT_M])


def window_segments(path, start_m, length_m):
    """The stretch [start_m, start_m + length_m] of a GPX track, as segments."""
    kept, cum = cc.track(cc.gpx_points(path))
    j0, first = point_at(kept, cum, start_m)
    j1, last = point_at(kept, cum, start_m + length_m)
    pts = [first] + kept[j0:j1] + [last]
    return segments_of(pts, [0.0] + [c - start_m for c in cum[j0:j1]] + [length_m])


def segments_of(pts, cum):
    step, where, _, grades = cc.smoothed_profile(cum, [p[2] for p in pts])
    assert len(grades) == 1200 and step == 10.0, (len(grades), step)
    pos = []
    for (i, f) in where:
        p, q = pts[i], pts[i + 1]
        pos.append((p[0] + f * (q[0] - p[0]), p[1] + f * (q[1] - p[1])))
    return [{'length_m': 10.0, 'grade': round(g, 7), 'heading_deg': round(bearing(pos[i], pos[i + 1]), 3)}
            for i, g in enumerate(grades)]


def write(name, doc):
    path = f'{OUT}/{name}.json'
    segs = doc['course']['segments']
    lines = [json.dumps(s, separators=(', ', ': ')) for s in segs]
    course = '{"segments": [\n    ' + ',\n    '.join(lines) + ']}'
    body = ',\n  '.join(f'{json.dumps(k)}: {course if k == "course" else json.dumps(v)}' for k, v in doc.items())
    open(path, 'w').write('{\n  ' + body + '\n}\n')
    print(path, os.path.getsize(path), 'bytes', len(segs), 'segments')


def main():
    segs = porec_segments()
    base = {
        'rider': {'mass_kg': 78, 'cda_m2': 0.27},
        'course': {'segments': segs},
        'environment': {'air_density_kg_m3': 1.2, 'wind_speed_mps': 3, 'wind_from_deg': 250},
        'limits': None,
        'options': {'cue_interval_m': 80, 'start_speed_mps': 9.0, 'strategy': 'optimal', 'include_profile': False},
    }
    for name, limits in [
        ('porec-12km-segments-mean-max', {'mean_power_w': 230, 'max_power_w': 400}),
        ('porec-12km-segments-peak-30s', {'mean_power_w': 230, 'max_power_w': 450, 'peak_30s_w': 350}),
        ('porec-12km-segments-np', {'normalized_power_w': 235, 'max_power_w': 400}),
        ('porec-12km-segments-w-prime', {'cp_w': 240, 'w_prime_j': 18000, 'max_power_w': 450}),
        ('porec-12km-segments-w-prime-30s', {'cp_w': 240, 'w_prime_j': 18000, 'max_power_w': 450, 'peak_30s_w': 350}),
        ('porec-12km-segments-w-prime-mean', {'mean_power_w': 230, 'max_power_w': 450, 'cp_w': 240, 'w_prime_j': 18000}),
        ('porec-12km-segments-every-limit',
         {'mean_power_w': 230, 'max_power_w': 450, 'peak_30s_w': 350, 'cp_w': 240, 'w_prime_j': 18000}),
    ]:
        write(name, dict(base, limits=limits))
    ardennes = dict(base, course={'segments': window_segments('tests/data/ardennes-4078723797.gpx', 20000.0, CUT_M)})
    write('ardennes-km20-32-segments-w-prime', dict(ardennes, limits={'cp_w': 240, 'w_prime_j': 18000, 'max_power_w': 450}))
    research = json.load(open(f'{OUT}/research-mean-bounds.json'))
    research['options'] = dict(research['options'], strategy='optimal')
    for name, limits in [
        ('research-np', {'normalized_power_w': 280, 'max_power_w': 400}),
        ('research-peak-30s', {'mean_power_w': 280, 'max_power_w': 450, 'peak_30s_w': 330}),
    ]:
        write(name, dict(research, limits=limits))


if __name__ == '__main__':
    main()
