#!/usr/bin/env python3
"""The pacing problem of docs/model.md solved by a general-purpose NLP solver
(IPOPT, through CasADi's automatic differentiation), written from docs/model.md,
not from velopace's Rust code — the oracle for velopace's optimiser.

Discretisation: one power per cue interval (docs/model.md); within each interval
the distance-domain equation of docs/model.md is integrated by classical RK4 on
u = v²/2 (with time as a second state) in fixed steps of at most 2.5 m, never
across a change of gradient or wind. Multiple shooting: the speed at every
cue boundary is a variable tied by an equality constraint (with an NP or
peak-30 s limit the clock and the work are such states too); the finish
time is minimised under the request's mean-power, work, NP, peak-30 s,
power-bound and CP/W′ limits (the subset of docs/model.md used by
tests/data/ipopt/*.json: segments courses without corners, constant wind,
a given start speed).

W′ balance (docs/model.md, Skiba): each interval gets a recovery power
r ≥ max(0, CP − P) — two smooth constraints — and its balance step is
b' = W′ − (W′ − b)·exp(−r·τ/W′) − (P − CP + r)·τ, τ the interval's time.
At r = max(0, CP − P) this is the model's step on either side of CP; for b ≥ 0
any larger r gives a lower b' (exp(−x) ≥ 1 − x) and b' grows with b, so
every feasible point here has the model's balance ≥ 0 too, and the model's optimum
is feasible here: the optimal times agree, without the kink at CP.
b' ≥ 0 at every cue boundary (the balance is monotone within an interval).

NP and peak 30 s (docs/model.md). With either limit the clock t_k and the work
E_k (kJ) at every cue boundary become shooting states too (t_0 = E_0 = 0,
t_K = T is the objective). P(t) is P_k on [t_k, t_(k+1)], so the cumulative
work E(t) is piecewise linear and Pbar30(t) = (E(t) − E(t − 30))/30 (from
t = 30 s on; E(t)/t before) is affine in t between consecutive points of
{t_k} ∪ {t_i + 30}. Which interval each lagged boundary t_i + 30 falls in —
the "layout" — depends on the variables, so it is fixed for one IPOPT solve
and re-derived from the solution; the solve is repeated, warm-started, until
the layout no longer changes (2 solves on every problem here). For a fixed
layout every formula below is a smooth (polynomial, or for the first 30 s
rational and log) function of the variables — IPOPT sees no kinks — and
where the assigned t_i + 30 has strayed outside its interval during the
iterations the formulas are simply the smooth continuation of the pieces; at
the final solve the layout is the solution's own, so its constraints are
exactly the model's there (the script prints how close any t_i + 30 comes to a
cue boundary; there the layout would be ambiguous).
- NP: on a piece [a, b] where t − 30 lies in interval m, Pbar30 is affine
  and ∫ y⁴ = (b − a)(y_a⁴ + y_a³y_b + y_a²y_b² + y_a y_b³ + y_b⁴)/5, exactly.
  Before t = 30 s (t_0 + 30, itself a lagged boundary), in interval k ≥ 1,
  Pbar30 = E(t)/t = P_k + c/t with c = E_k − P_k t_k, integrated in closed
  form (powers of 1/t and a log); in interval 0 it is P_0. Constraint:
  ∫ (Pbar30/NP_max)⁴ dt ≤ T, i.e. NP ≤ NP_max.
- peak 30 s: the mean over [s, s + 30] is piecewise linear in s with breaks
  where s or s + 30 meets a cue boundary, so its maximum is at such a break:
  one constraint for each window starting at a cue boundary t_i (t_i + 30 < T)
  and each window ending at one, t_j (t_j > 30), with the work at the other
  end on the linear piece of the layout's interval. Only whole windows
  inside [0, T] count (windows past the finish are covered by the one ending
  at T, those before the start by the one starting at 0): no partial window
  at the start, unlike NP.
After the solve the script recomputes NP and the max 30 s power from the
optimum by brute force on a 0.01 s grid and prints them beside the limits.

Usage: python3 ipopt_check.py REQUEST.json OUT.json
writes {"predicted_time_s": T, "per_interval_w": [...], "solver": "..."}.
Requires: pip install casadi numpy (CasADi bundles IPOPT).
"""
import bisect
import json
import math
import sys

import casadi as ca

G = 9.80665
MAX_STEP_M = 2.5
WINDOW_S = 30.0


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
    funcs = []
    powers = ca.MX.sym('P', k_count)
    speeds = ca.MX.sym('v', k_count - 1)
    cp, w_prime = limits.get('cp_w'), limits.get('w_prime_j')
    recovery = ca.MX.sym('r', k_count if cp is not None else 0)
    # NP and the 30 s windows need the clock and the work at every cue
    # boundary: multiple-shooting states too (work in kJ).
    timed = 'normalized_power_w' in limits or 'peak_30s_w' in limits
    clock = ca.MX.sym('t', k_count if timed else 0)
    work = ca.MX.sym('e', k_count if timed else 0)
    x = ca.vertcat(powers, speeds, recovery, clock, work)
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
        funcs.append(cache[key])
        v_end, tau = cache[key](v, powers[k])
        if timed:
            g += [clock[k] - (clock[k - 1] if k else 0) - tau, work[k] - (work[k - 1] if k else 0) - powers[k] * tau / 1000]
            lbg += [0.0, 0.0]
            ubg += [0.0, 0.0]
        else:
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
    if timed:
        total_t = clock[k_count - 1]
        total_w = 1000 * work[k_count - 1]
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
    n_r = k_count if cp is not None else 0
    guess_r = max(0.0, cp - guess_p) if cp is not None else 0.0
    x0 = [guess_p] * k_count + [v0] * (k_count - 1) + [guess_r] * n_r
    lbx = [lo] * k_count + [0.5] * (k_count - 1) + [0.0] * n_r
    ubx = [hi] * k_count + [40.0] * (k_count - 1) + [ca.inf] * n_r
    opts = {'ipopt.tol': 1e-10, 'ipopt.print_level': 0, 'print_time': False}
    if not timed:
        nlp = {'x': x, 'f': total_t, 'g': ca.vertcat(*g)}
        solver = ca.nlpsol('pacing', 'ipopt', nlp, opts)
        sol = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        stats = solver.stats()
        status = f"{stats['return_status']}, {stats['iter_count']} iterations"
    else:
        # Start from constant power at the tightest of the power limits,
        # ridden forward, so the start is feasible and its clock consistent.
        guess_p = min(limits.get(n, 1e9) for n in ('mean_power_w', 'normalized_power_w', 'peak_30s_w'))
        guess_p = min(max(guess_p if guess_p < 1e9 else 250.0, lo), hi)
        x0[:k_count] = [guess_p] * k_count
        vv, tt, ee, ts, es = v0, 0.0, 0.0, [], []
        for k in range(k_count):
            v_end, tau = (float(y) for y in funcs[k](vv, guess_p))
            tt, ee = tt + tau, ee + guess_p * tau / 1000
            ts.append(tt)
            es.append(ee)
            if k + 1 < k_count:
                x0[k_count + k] = v_end
            vv = v_end
        x0 += ts + es
        lbx += [0.0] * (2 * k_count)
        ubx += [ca.inf] * (2 * k_count)
        fixed = (g, lbg, ubg)
        layout = None
        iterations = []
        for _ in range(20):
            times = x0[len(x0) - 2 * k_count:len(x0) - k_count]
            new_layout = window_layout(times, k_count)
            if new_layout == layout:
                break
            layout = new_layout
            gw, lw, uw = window_constraints(layout, limits, powers, clock, work, k_count)
            nlp = {'x': x, 'f': total_t, 'g': ca.vertcat(*(fixed[0] + gw))}
            solver = ca.nlpsol('pacing', 'ipopt', nlp, opts)
            sol = solver(x0=x0, lbx=lbx, ubx=ubx, lbg=fixed[1] + lw, ubg=fixed[2] + uw)
            stats = solver.stats()
            iterations.append(stats['iter_count'])
            if not stats['success']:
                break
            x0 = [float(y) for y in sol['x'].full().ravel()]
        else:
            raise SystemExit('the 30 s window layout did not settle in 20 solves')
        status = (f"{stats['return_status']}, {'+'.join(map(str, iterations))} iterations "
                  f"({len(iterations)} solves until the 30 s window layout settled)")
        check_windows(x0, k_count, limits)
    result = {
        'request': request_path.split('/')[-1],
        'predicted_time_s': float(sol['f']),
        'per_interval_w': [float(p) for p in sol['x'][:k_count].full().ravel()],
        'solver': f"IPOPT via CasADi {ca.__version__}: {status}",
    }
    json.dump(result, open(out_path, 'w'), indent=1)
    print(result['request'], result['predicted_time_s'], result['solver'])


def window_layout(times, k_count):
    """For every cue boundary t_i (i < K, t_0 = 0): the interval k with
    t_k <= t_i + 30 < t_(k+1), or K when t_i + 30 is past the finish."""
    t = [0.0] + list(times)
    return tuple(min(bisect.bisect_right(t, t[i] + WINDOW_S) - 1, k_count) if t[i] + WINDOW_S < t[-1] else k_count
                 for i in range(k_count))


def window_constraints(layout, limits, powers, clock, work, k_count):
    """NP and peak-30 s constraints for one layout of the lagged boundaries
    t_i + 30 among the cue intervals (see the module docstring)."""
    t = [0] + [clock[k] for k in range(k_count)]
    e = [0] + [1000 * work[k] for k in range(k_count)]

    def e_at(m, s):  # cumulative work at time s on interval m's (linear) piece
        return e[m] + powers[m] * (s - t[m])

    g, lbg, ubg = [], [], []
    if 'normalized_power_w' in limits:
        npw = limits['normalized_power_w']
        integral = 0
        for k in range(k_count):
            lagged = [i for i in range(k_count) if layout[i] == k]
            before = [i for i in range(k_count) if layout[i] < k]
            lags = [before[-1] if before else -1] + lagged
            cuts = [t[k]] + [t[i] + WINDOW_S for i in lagged] + [t[k + 1]]
            for m, a, b in zip(lags, cuts, cuts[1:]):
                if m >= 0:  # full window: Pbar30 affine in time on [a, b]
                    ya = (e_at(k, a) - e_at(m, a - WINDOW_S)) / (WINDOW_S * npw)
                    yb = (e_at(k, b) - e_at(m, b - WINDOW_S)) / (WINDOW_S * npw)
                    integral += (b - a) * (ya ** 4 + ya ** 3 * yb + ya ** 2 * yb ** 2 + ya * yb ** 3 + yb ** 4) / 5
                elif k == 0:  # first interval, t < 30: Pbar30 = P_0
                    integral += (b - a) * (powers[0] / npw) ** 4
                else:  # t < 30: Pbar30 = E(t)/t = P + c/t, integrated in closed form
                    p = powers[k] / npw
                    c = (e[k] - powers[k] * t[k]) / npw
                    integral += (p ** 4 * (b - a) + 4 * p ** 3 * c * ca.log(b / a) + 6 * p ** 2 * c ** 2 * (1 / a - 1 / b)
                                 + 2 * p * c ** 3 * (1 / a ** 2 - 1 / b ** 2) + c ** 4 / 3 * (1 / a ** 3 - 1 / b ** 3))
        g.append(integral - t[k_count])  # (1/T) ∫ (Pbar30/NP)^4 dt <= 1
        lbg.append(-ca.inf)
        ubg.append(0.0)
    if 'peak_30s_w' in limits:
        cap = WINDOW_S * limits['peak_30s_w']
        for i in range(k_count):  # windows starting at t_i that end before the finish
            k = layout[i]
            if k < k_count:
                g.append((e_at(k, t[i] + WINDOW_S) - e[i]) / cap)
                lbg.append(-ca.inf)
                ubg.append(1.0)
        for j in range(1, k_count + 1):  # windows ending at t_j that start after 0
            starts = [i for i in range(k_count) if layout[i] <= j - 1]
            if starts:
                m = starts[-1]
                g.append((e[j] - e_at(m, t[j] - WINDOW_S)) / cap)
                lbg.append(-ca.inf)
                ubg.append(1.0)
    return g, lbg, ubg


def check_windows(x, k_count, limits):
    """The optimum's NP and max 30 s power, recomputed by brute force on a
    0.01 s grid (numpy), and the closest approach of a lagged boundary
    t_i + 30 to a cue boundary (the layout is ambiguous there)."""
    import numpy as np
    p = np.array(x[:k_count])
    t = np.concatenate([[0.0], x[len(x) - 2 * k_count:len(x) - k_count]])
    e = np.concatenate([[0.0], np.cumsum(p * np.diff(t))])
    grid = np.linspace(0.0, t[-1], int(t[-1] / 0.01) + 1)
    eg = np.interp(grid, t, e)
    lag = np.interp(np.maximum(grid - WINDOW_S, 0.0), t, e)
    pbar = np.where(grid > 0, (eg - lag) / np.maximum(np.minimum(grid, WINDOW_S), 1e-12), p[0])
    f = pbar ** 4
    h = grid[1] - grid[0]
    npw = (np.sum((f[1:] + f[:-1]) * h / 2) / t[-1]) ** 0.25
    a = np.concatenate([t[t + WINDOW_S <= t[-1]], t[t >= WINDOW_S] - WINDOW_S])
    peak = np.max((np.interp(a + WINDOW_S, t, e) - np.interp(a, t, e)) / WINDOW_S)
    a = grid[grid + WINDOW_S <= t[-1]]
    peak_grid = np.max((np.interp(a + WINDOW_S, t, e) - np.interp(a, t, e)) / WINDOW_S)
    gap = np.min(np.abs((t[:-1, None] + WINDOW_S) - t[None, :]))
    print(f"check: NP {npw:.6f} W (limit {limits.get('normalized_power_w')}), max 30 s {peak:.6f} W "
          f"(on the 0.01 s grid {peak_grid:.6f} W, limit {limits.get('peak_30s_w')}), closest t_i + 30 to a cue boundary {gap:.3g} s")


if __name__ == '__main__':
    main(sys.argv[1], sys.argv[2])
