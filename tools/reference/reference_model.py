#!/usr/bin/env python3
"""An independent implementation of docs/model.md (written from docs/model.md, not from
velopace's Rust code), used to check velopace's finishing times.

Method, deliberately different from velopace's: classical RK4 in TIME with a
fixed 5 ms step on (s, v); gradient, heading, wind and power are looked up at
each stage's position/time; bends are honoured by clamping v to the braking
envelope min_c sqrt(v_c² + 2·a·(s_c − s)) after every step; the finish time is
interpolated linearly in the last step. It reads the subset of the docs/model.md
request used by tests/data/reference/*.json (segments courses).

Usage: python3 reference_model.py REQUEST.json...   -> prints "name time_s"
"""
import json
import math
import sys

G = 9.80665
DT = 0.005


def density(env, mean_elev):
    if 'air_density_kg_m3' in env:
        return env['air_density_kg_m3']
    if not any(k in env for k in ('temperature_c', 'pressure_hpa', 'relative_humidity_pct', 'altitude_m')):
        return 1.225
    t = env.get('temperature_c', 15.0)
    rh = env.get('relative_humidity_pct', 0.0) / 100.0
    if 'pressure_hpa' in env:
        p = env['pressure_hpa'] * 100.0
    else:
        h = env.get('altitude_m', mean_elev)
        p = 101325.0 * (1 - 2.25577e-5 * h) ** 5.25588
    es = 611.21 * math.exp((18.678 - t / 234.5) * (t / (257.14 + t)))
    pv = rh * es
    tk = t + 273.15
    return (p - pv) / (287.058 * tk) + pv / (461.495 * tk)


class Model:
    def __init__(self, req):
        r = req['rider']
        self.m = r['mass_kg']
        self.cda = r.get('cda_m2')
        self.table = [(p['yaw_deg'], p['cda_m2']) for p in r.get('cda_yaw_table', [])]
        self.crr = r.get('crr', 0.004)
        self.eta = r.get('drivetrain_efficiency', 0.976)
        self.meff = self.m + r.get('wheel_inertia_kg_m2', 0.14) / r.get('wheel_radius_m', 0.311) ** 2
        self.bearing = r.get('bearing_losses', True)
        lean = math.radians(r.get('max_lean_deg', 40.0))
        # The bend's lateral acceleration: the lean's bound or the practical
        # limit (docs/corners.md), whichever is smaller.
        a_lat = min(G * math.tan(lean), r.get('max_lateral_accel_mps2', 1.27))
        self.brake = r.get('max_brake_mps2', 4.0)
        segs = req['course']['segments']
        self.segs = []
        s = 0.0
        elev = 0.0
        area = 0.0
        for sg in segs:
            self.segs.append((s, s + sg['length_m'], sg['grade'], sg.get('heading_deg'), sg.get('crr', self.crr)))
            area += sg['length_m'] * (elev + 0.5 * sg['grade'] * sg['length_m'])
            elev += sg['grade'] * sg['length_m']
            s += sg['length_m']
        self.length = s
        self.corners = []
        s = 0.0
        for sg in segs:
            s += sg['length_m']
            if 'corner_radius_m' in sg:
                self.corners.append((s, math.sqrt(sg['corner_radius_m'] * a_lat)))
        env = req.get('environment', {})
        self.rho = density(env, area / self.length)
        if 'wind_by_distance' in env:
            self.wind = [(w['start_m'], w['wind_speed_mps'], w['wind_from_deg']) for w in env['wind_by_distance']]
        else:
            self.wind = [(0.0, env.get('wind_speed_mps', 0.0), env.get('wind_from_deg', 0.0))]
        opts = req.get('options', {})
        self.cue = opts.get('cue_interval_m', 80.0)
        pw = req['power']
        if 'constant_w' in pw:
            self.power = lambda s, t: pw['constant_w']
        elif 'per_interval_w' in pw:
            arr = pw['per_interval_w']
            self.power = lambda s, t: arr[min(len(arr) - 1, int(s // self.cue))]
        elif 'by_distance_w' in pw:
            arr = pw['by_distance_w']
            self.power = lambda s, t: [p for (x, p) in arr if x <= s][-1]
        else:
            arr = pw['by_time_w']
            self.power = lambda s, t: [p for (x, p) in arr if x <= t][-1]
        self.start = opts.get('start_speed_mps')

    def seg_at(self, s):
        for sg in self.segs:
            if s < sg[1]:
                return sg
        return self.segs[-1]

    def cda_at(self, yaw):
        if not self.table:
            return self.cda
        yaw = abs(yaw)
        if yaw <= self.table[0][0]:
            return self.table[0][1]
        for (y0, c0), (y1, c1) in zip(self.table, self.table[1:]):
            if yaw <= y1:
                return c0 + (c1 - c0) * (yaw - y0) / (y1 - y0)
        return self.table[-1][1]

    def accel(self, s, v, t):
        _, _, grade, heading, crr = self.seg_at(s)
        w = [x for x in self.wind if x[0] <= s][-1]
        head = cross = 0.0
        if heading is not None and w[1] != 0:
            rel = math.radians(w[2] - heading)
            head, cross = w[1] * math.cos(rel), w[1] * math.sin(rel)
        va = v + head
        cda = self.cda_at(math.degrees(math.atan2(cross, va)))
        th = math.atan(grade)
        f = 0.5 * self.rho * cda * va * abs(va) + crr * self.m * G * math.cos(th) + self.m * G * math.sin(th)
        if self.bearing:
            f += 0.091 + 0.0087 * v
        prop = self.eta * self.power(s, t) / max(v, 1.0)
        return (prop - f) / self.meff

    def envelope(self, s):
        best = float('inf')
        for sc, vc in self.corners:
            if sc >= s:
                best = min(best, math.sqrt(vc * vc + 2 * self.brake * (sc - s)))
        return best

    def steady_flat(self, p):
        lo, hi = 0.0, 200.0
        cda = self.cda_at(0.0)
        for _ in range(200):
            v = 0.5 * (lo + hi)
            f = 0.5 * self.rho * cda * v * v + self.crr * self.m * G + ((0.091 + 0.0087 * v) if self.bearing else 0.0)
            if self.eta * p / max(v, 1.0) > f:
                lo = v
            else:
                hi = v
        return lo

    def ride(self, v0):
        s, v, t = 0.0, min(v0, self.envelope(0.0)), 0.0
        work = 0.0
        while True:
            a1 = self.accel(s, v, t)
            s2, v2 = s + 0.5 * DT * v, v + 0.5 * DT * a1
            a2 = self.accel(s2, v2, t + 0.5 * DT)
            s3, v3 = s + 0.5 * DT * v2, v + 0.5 * DT * a2
            a3 = self.accel(s3, v3, t + 0.5 * DT)
            s4, v4 = s + DT * v3, v + DT * a3
            a4 = self.accel(s4, v4, t + DT)
            sn = s + DT / 6 * (v + 2 * v2 + 2 * v3 + v4)
            vn = v + DT / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
            work += self.power(s, t) * DT
            vn = min(vn, self.envelope(sn))
            if vn < 0.5 and t > 5.0:
                raise RuntimeError(f'stall at {sn:.0f} m')
            if sn >= self.length:
                frac = (self.length - s) / (sn - s)
                return t + frac * DT, work
            s, v, t = sn, vn, t + DT

    def finish_time(self):
        if self.start is not None:
            return self.ride(self.start)[0]
        # Default start: steady flat speed at the ride's own mean power (fixed point).
        p = self.power(0.0, 0.0)
        for _ in range(30):
            t, work = self.ride(self.steady_flat(p))
            if abs(work / t - p) < 1e-4:
                break
            p = work / t
        return self.ride(self.steady_flat(p))[0]


for path in sys.argv[1:]:
    req = json.load(open(path))
    print(path.rsplit('/', 1)[-1], f"{Model(req).finish_time():.4f}")
