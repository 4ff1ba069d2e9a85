#!/usr/bin/env python3
"""Independent check of `velopace ride` (docs/rides.md), written from the
page's rules only: samples with a time, sorted; samples sharing a
timestamp merged (each field the mean of those that have it); pauses are
gaps of more than 10 s; stops are runs of samples slower than 1 m/s,
within the recording, lasting at least 5 s (to the next sample); moving
time is the elapsed time less pauses and stops; each sample's power holds
until the next sample, pauses left out; normalized power is the fourth-
power mean of the 30 s rolling mean (a partial window over the first 30 s),
here integrated numerically on a fine grid; the best 30 s is the highest
full-window mean; W' balance by the Skiba differential model, exact per
piece. Prints the figures tests/rides.rs asserts.

Usage: python3 ride_check.py [--cp-w W --w-prime-j J] FILE...   (needs `pip install fitparse` for .fit)
"""
import argparse
import gzip
import io
import math
import xml.etree.ElementTree as ET
from datetime import datetime, timezone

PAUSE_GAP_S, STOP_SPEED, STOP_MIN_S, WINDOW = 10.0, 1.0, 5.0, 30.0


def raw_bytes(path):
    data = open(path, 'rb').read()
    return gzip.decompress(data) if data[:2] == b'\x1f\x8b' else data


def iso(text):
    t = datetime.fromisoformat(text.strip().replace('Z', '+00:00'))
    if t.tzinfo is None:
        t = t.replace(tzinfo=timezone.utc)
    return t.timestamp()


def local(tag):
    return tag.rsplit('}', 1)[-1]


def read_fit(path):
    import fitparse
    out = []
    for m in fitparse.FitFile(io.BytesIO(raw_bytes(path))).get_messages('record'):
        v = {f.name: f.value for f in m}
        if v.get('timestamp') is None:
            continue
        ts = v['timestamp'].replace(tzinfo=timezone.utc).timestamp()
        speed = v.get('enhanced_speed', v.get('speed'))
        out.append({'t': ts, 'power': v.get('power'), 'speed': speed})
    return out


def read_gpx(path):
    out = []
    for p in ET.fromstring(raw_bytes(path)).iter():
        if local(p.tag) != 'trkpt':
            continue
        t = next((c.text for c in p if local(c.tag) == 'time'), None)
        if t is None:
            continue
        power = None
        for c in p.iter():
            if local(c.tag) in ('power', 'PowerInWatts') and c.text:
                power = float(c.text)
        out.append({'t': iso(t), 'power': power, 'speed': None, 'lat': float(p.get('lat')), 'lon': float(p.get('lon'))})
    return out


def hav(a, b):
    p1, p2 = math.radians(a[0]), math.radians(b[0])
    dl = math.radians(b[1] - a[1])
    h = math.sin((p2 - p1) / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * 6371008.8 * math.asin(min(1.0, math.sqrt(h)))


def merged(samples):
    samples.sort(key=lambda s: s['t'])
    out, dup = [], 0
    for s in samples:
        if out and out[-1]['group'][0]['t'] == s['t']:
            out[-1]['group'].append(s)
            dup += 1
        else:
            out.append({'group': [s]})
    rows = []
    for g in out:
        row = {'t': g['group'][0]['t']}
        for key in ('power', 'speed', 'lat', 'lon'):
            vals = [x[key] for x in g['group'] if x.get(key) is not None]
            row[key] = sum(vals) / len(vals) if vals else None
        rows.append(row)
    return rows, dup


def check(path, cp, wp):
    samples = read_fit(path) if path.lower().replace('.gz', '').endswith('.fit') else read_gpx(path)
    rows, dup = merged(samples)
    t0 = rows[0]['t']
    t = [r['t'] - t0 for r in rows]
    if all(r['speed'] is None for r in rows):
        # Speed from the distance along the positions, over the neighbouring samples.
        d = [0.0]
        for a, b in zip(rows, rows[1:]):
            d.append(d[-1] + hav((a['lat'], a['lon']), (b['lat'], b['lon'])))
        n = len(rows)
        for k in range(n):
            a, b = max(k - 1, 0), min(k + 1, n - 1)
            rows[k]['speed'] = max(0.0, (d[b] - d[a]) / (t[b] - t[a])) if t[b] > t[a] else None
    pauses = [(t[k - 1], t[k]) for k in range(1, len(t)) if t[k] - t[k - 1] > PAUSE_GAP_S]
    stops, k, n = [], 0, len(t)
    slow = lambda k: rows[k]['speed'] is not None and rows[k]['speed'] < STOP_SPEED
    while k < n:
        if not slow(k):
            k += 1
            continue
        first = k
        while k + 1 < n and slow(k + 1) and t[k + 1] - t[k] <= PAUSE_GAP_S:
            k += 1
        end = t[k + 1] if k + 1 < n and t[k + 1] - t[k] <= PAUSE_GAP_S else t[k]
        if end - t[first] >= STOP_MIN_S:
            stops.append((t[first], end))
        k += 1
    pieces = [(t[k] - t[k - 1], rows[k - 1]['power'] or 0.0) for k in range(1, n) if t[k] - t[k - 1] <= PAUSE_GAP_S]
    pieces = [p for p in pieces if p[0] > 0]
    T = sum(p[0] for p in pieces)
    work = sum(dt * p for dt, p in pieces)
    knots, cum = [0.0], [0.0]
    for dt, p in pieces:
        knots.append(knots[-1] + dt)
        cum.append(cum[-1] + dt * p)

    def W(x):
        # Cumulative work at time x (binary search over the knots).
        lo, hi = 0, len(knots) - 1
        if x <= 0:
            return 0.0
        if x >= knots[-1]:
            return cum[-1]
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if knots[mid] <= x:
                lo = mid
            else:
                hi = mid
        return cum[lo] + pieces[lo][1] * (x - knots[lo])

    # NP: midpoint rule on a 0.02 s grid.
    h = 0.02
    steps = int(round(T / h))
    total = 0.0
    for i in range(steps):
        x = (i + 0.5) * h
        m = W(x) / x if x < WINDOW else (W(x) - W(x - WINDOW)) / WINDOW
        total += m ** 4 * h
    np_w = (total / T) ** 0.25
    # Best 30 s: the rolling mean is linear between knots t_i and t_i + 30.
    cand = [x for x in knots if x >= WINDOW] + [x + WINDOW for x in knots if x + WINDOW <= T]
    best30 = max((W(x) - W(x - WINDOW)) / WINDOW for x in cand) if T > WINDOW else work / T
    lowest = None
    if cp is not None:
        b = lowest = wp
        for dt, p in pieces:
            b = b - (p - cp) * dt if p > cp else wp - (wp - b) * math.exp(-(cp - p) * dt / wp)
            lowest = min(lowest, b)
    paused = sum(b - a for a, b in pauses)
    stopped = sum(b - a for a, b in stops)
    print(f"{path.split('/')[-1]}: samples {len(rows)} merged {dup} elapsed_s {t[-1]:.3f} moving_s {t[-1] - paused - stopped:.3f} "
          f"pauses {len(pauses)} stops {len(stops)} duration_s {T:.3f} work_j {work:.3f} mean_w {work / T:.4f} np_w {np_w:.4f} "
          f"max30_w {best30:.4f} max_w {max(p for _, p in pieces):.1f}" + (f" lowest_wbal_j {lowest:.3f}" if lowest is not None else ""))


if __name__ == '__main__':
    ap = argparse.ArgumentParser()
    ap.add_argument('--cp-w', type=float)
    ap.add_argument('--w-prime-j', type=float)
    ap.add_argument('files', nargs='+')
    a = ap.parse_args()
    for f in a.files:
        check(f, a.cp_w, a.w_prime_j)
