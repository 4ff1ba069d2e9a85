#!/usr/bin/env python3
"""The pacing problem of SPEC §4 solved by a general-purpose NLP solver
(IPOPT, through CasADi's automatic differentiation), written from SPEC.md,
not from velopace's Rust code — the oracle for velopace's optimiser.

Discretisation: one power per cue interval (SPEC §4); within each interval
the distance-domain equation of SPEC §2 is integrated by classical RK4 on
u = v²/2 (with time as a second state) in fixed steps of at most 2.5 m, never
across a change of gradient or wind. Multiple shooting: speed, time and work
at every cue boundary are variables tied by equality constraints; the finish
time is minimised under the request's mean-power, work, power-bound and
CP/W′ limits (the subset of SPEC §7 used by tests/data/ipopt/*.json:
segments courses without corners, constant wind, a given start speed).

W′ balance (SPEC §4, Skiba): each interval gets a recovery power
r ≥ max(0, CP − P) — two smooth constraints — and its balance step is
b' = W′ − (W′ − b)·exp(−r·τ/W′) − (P − CP + r)·τ, τ the interval's time.
At r = max(0, CP − P) this is SPEC's step on either side of CP; for b ≥ 0
any larger r gives a lower b' (exp(−x) ≥ 1 − x) and b' grows with b, so
every feasible point here has SPEC's balance ≥ 0 too, and SPEC's optimum
is feasible here: the optimal times agree, without the kink at CP.
b' ≥ 0 at every cue boundary (the balance is monotone within an interval).

Usage: python3 ipopt_check.py REQUEST.json OUT.json
writes {"predicted_time_s": T, "per_interval_w": [...], "solver": "..."}.
Requires: pip install casadi numpy (CasADi bundles IPOPT).
"""
import json
import math
import sys

import casadi as ca

G = 9.80665
MAX_STEP_M = 2.5


def main(request_path, out_path):
    req = json.load(open(request_path))
    rider = req['rider']
    mass = rider['mass_kg']
    cda = rider['cda_m2']
    crr = rider.get('crr', 0.004)
    eta = rider.get('drivetrain_efficiency', 0.976)
    inertia = rider.get('wheel_inertia_kg_m2', 0.14)
    radius = rider.get('wheel_radius_m', 0.311)
    bearings = rider.get('bearing_losses', True)
    m_eff = mass + inertia / radius ** 2
    env = req['environment']
    rho = env['air_density_kg_m3']
    wind = env.get('wind_speed_mps', 0.0)
    wind_from = env.get('wind_from_deg', 0.0)
    limits = req['limits']
    options = req['options']
    cue = options.get('cue_interval_m', 80.0)
    v0 = options['start_speed_mps']

    # Sections: (start, end, grade, headwind).
    sections = []
    s = 0.0
    for seg in req['course']['segments']:
        head = seg.get('heading_deg')
        hw = wind * math.cos(math.radians(wind_from - head)) if head is not None and wind else 0.0
        sections.append((s, s + seg['length_m'], seg['grade'], hw))
        s += seg['length_m']
    distance = s
    k_count = int(math.ceil(distance / cue - 1e-9))
    bounds = [(k * cue, min((k + 1) * cue, distance)) for k in range(k_count)]

    def slope(u, p, grade, hw):
        v = ca.sqrt(2 * u)
        va = v + hw
        theta = math.atan(grade)
        resist = 0.5 * rho * cda * va * ca.fabs(va) + crr * mass * G * math.cos(theta) + mass * G * math.sin(theta)
        if bearings:
            resist = resist + 0.091 + 0.0087 * v
        drive = eta * p / ca.fmax(v, 1.0)
        return (drive - resist) / m_eff, 1.0 / v

    # One CasADi function per interval shape: pieces of (length, grade, headwind).
    def interval_function(k):
        a, b = bounds[k]
        pieces = []
        for (s0, s1, grade, hw) in sections:
            lo, hi = max(a, s0), min(b, s1)
            if hi - lo > 1e-9:
                pieces.append((hi - lo, grade, hw))
        v_in = ca.SX.sym('v')
        p = ca.SX.sym('p')
        u = 0.5 * v_in ** 2
        t = 0
        for (length, grade, hw) in pieces:
            n = max(1, int(math.ceil(length / MAX_STEP_M)))
            h = length / n
            for _ in range(n):
                k1, g1 = slope(u, p, grade, hw)
                k2, g2 = slope(u + 0.5 * h * k1, p, grade, hw)
                k3, g3 = slope(u + 0.5 * h * k2, p, grade, hw)
                k4, g4 = slope(u + h * k3, p, grade, hw)
                t = t + h / 6 * (g1 + 2 * g2 + 2 * g3 + g4)
                u = u + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return ca.Function('interval', [v_in, p], [ca.sqrt(2 * u), t])

    cache = {}
    powers = ca.MX.sym('P', k_count)
    speeds = ca.MX.sym('v', k_count - 1)
    cp, w_prime = limits.get('cp_w'), limits.get('w_prime_j')
    recovery = ca.MX.sym('r', k_count if cp is not None else 0)
    x = ca.vertcat(powers, speeds, recovery)
    balance = w_prime
    g, lbg, ubg = [], [], []
    total_t = 0
    total_w = 0
    v = v0
    for k in range(k_count):
        a, b = bounds[k]
        key = tuple((max(a, s0) - a, min(b, s1) - a, gr, hw) for (s0, s1, gr, hw) in sections if min(b, s1) - max(a, s0) > 1e-9)
        if key not in cache:
            cache[key] = interval_function(k)
        v_end, tau = cache[key](v, powers[k])
        total_t = total_t + tau
        total_w = total_w + powers[k] * tau
        if cp is not None:
            r = recovery[k]
            balance = w_prime - (w_prime - balance) * ca.exp(-r * tau / w_prime) - (powers[k] - cp + r) * tau
            g += [balance, r + powers[k] - cp]
            lbg += [0.0, 0.0]
            ubg += [ca.inf, ca.inf]
        if k + 1 < k_count:
            g.append(v_end - speeds[k])
            lbg.append(0.0)
            ubg.append(0.0)
            v = speeds[k]
    if 'mean_power_w' in limits:
        g.append(total_w - limits['mean_power_w'] * total_t)
        lbg.append(-ca.inf)
        ubg.append(0.0)
    if 'work_j' in limits:
        g.append(total_w - limits['work_j'])
        lbg.append(-ca.inf)
        ubg.append(0.0)
    lo = limits.get('min_power_w', 0.0)
    hi = limits.get('max_power_w', 2000.0)
    guess_p = limits.get('mean_power_w', 250.0)
    nlp = {'x': x, 'f': total_t, 'g': ca.vertcat(*g)}
    solver = ca.nlpsol('pacing', 'ipopt', nlp, {'ipopt.tol': 1e-10, 'ipopt.print_level': 0, 'print_time': False})
    n_r = k_count if cp is not None else 0
    guess_r = max(0.0, cp - guess_p) if cp is not None else 0.0
    sol = solver(x0=[guess_p] * k_count + [v0] * (k_count - 1) + [guess_r] * n_r,
                 lbx=[lo] * k_count + [0.5] * (k_count - 1) + [0.0] * n_r,
                 ubx=[hi] * k_count + [40.0] * (k_count - 1) + [ca.inf] * n_r, lbg=lbg, ubg=ubg)
    stats = solver.stats()
    result = {
        'request': request_path.split('/')[-1],
        'predicted_time_s': float(sol['f']),
        'per_interval_w': [float(p) for p in sol['x'][:k_count].full().ravel()],
        'solver': f"IPOPT via CasADi {ca.__version__}: {stats['return_status']}, {stats['iter_count']} iterations",
    }
    json.dump(result, open(out_path, 'w'), indent=1)
    print(result['request'], result['predicted_time_s'], result['solver'])


if __name__ == '__main__':
    main(sys.argv[1], sys.argv[2])
