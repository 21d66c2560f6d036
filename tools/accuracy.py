#!/usr/bin/env python3
"""The accuracy table of docs/ACCURACY.md: each real-world effect of the simulator alone and all
together, judged as an independent check would judge a calibration.

For every instrument (seed) of a row it simulates a calibration flight and ground rotation with
the row's effects, a held-out flight (same instrument, another flight) and a held-out ground
site (other buried sources, another rotation), both as the survey sees them (in the bird, at the
flight's offsets, at the survey's temperature: between the cold flight and the warm ground),
runs `--batch`, applies the coefficient file with `apply`, and compares:

- held-out air: RMS of each corrected component (the truth is zero at altitude) / noise floor;
  the same flight with each head's sensor reading its core (`simulate --sensors-read-cores`,
  which no real sensor does: SPEC 4's formula takes the sensors' temperature, so cores that lag
  a survey's warming are an error no coefficient file removes, and this column is the same
  file without it); and the same flight with its heads steady at 11 degC (the cores at their
  sensors);
- held-out site: RMS of corrected minus the true tensor (what a perfect cross aligned with the
  AHRS frame measures) / noise floor;
- sigmas: the share of exported coefficients whose error against the simulator's truth is
  within 3 of their exported sigmas: the mixing terms or p, the offset change, and (where the
  file has them) the static rows of both logs' fit and each head's temperature terms, the
  truth linearised at the file's reference temperature.

Only the standard library; the solver under test can be any gradcal binary (`--solver`, e.g. an
older build for the "before" column), the simulator is `--gradcal`.

    python3 tools/accuracy.py                       # the whole table (a few minutes)
    python3 tools/accuracy.py --rows all --instruments 30
"""

import argparse
import concurrent.futures
import csv
import json
import math
import os
import re
import subprocess
import sys
import tempfile

FLOOR = math.sqrt(2) * 0.05 / 0.1
COMPONENTS = ["gxx", "gyx", "gzx", "gxz", "gyz", "gzz"]

# name -> simulate options (applied to every log of the row)
ROWS = {
    "ideal instrument": ["--ideal"],
    "ground offsets moved 2 nT": ["--ideal", "--ground-offset-change-nt", "2"],
    "AHRS 0.1 deg, 20 ms late, 2 % invalid": ["--ideal", "--ahrs-noise-deg", "0.1", "--ahrs-lag-ms", "20", "--ahrs-invalid", "0.02"],
    "AHRS 0.3 deg, 20 ms late, 2 % invalid": ["--ideal", "--ahrs-noise-deg", "0.3", "--ahrs-lag-ms", "20", "--ahrs-invalid", "0.02"],
    "AHRS 0.5 deg, 20 ms late, 2 % invalid": ["--ideal", "--ahrs-noise-deg", "0.5", "--ahrs-lag-ms", "20", "--ahrs-invalid", "0.02"],
    "rotation centre wanders 2 cm": ["--ideal", "--centre-motion-cm", "2"],
    "offset drift 0.01 nT / 15 min": ["--ideal", "--offset-drift-nt", "0.01"],
    "baselines off up to 0.1 mm": ["--ideal", "--baseline-error-mm", "0.1"],
    "baselines off up to 1 mm": ["--ideal", "--baseline-error-mm", "1"],
    "bird's field 5 nT in flight": ["--ideal", "--bird-field-nt", "5"],
    "scale 10 ppm/degC per axis": ["--ideal", "--temp-scale-ppm", "10"],
    "offset 0.1 nT/degC per axis": ["--ideal", "--temp-offset-nt", "0.1"],
    "quadratic terms only": ["--ideal", "--temp-quadratic-ppm", "0.01", "--temp-quadratic-offset-nt", "0.0005"],
    "scale and offset, cores 150 s behind, equal": ["--ideal", "--temp-scale-ppm", "10", "--temp-offset-nt", "0.1", "--core-lag-s", "150"],
    "scale and offset, cores 150 s behind, 5 % apart": ["--ideal", "--temp-scale-ppm", "10", "--temp-offset-nt", "0.1", "--core-lag-s", "150", "--core-lag-spread", "0.05"],
    "scale and offset, heads 0.2 degC apart": ["--ideal", "--temp-scale-ppm", "10", "--temp-offset-nt", "0.1", "--head-spread-c", "0.2"],
    "all together": [],
    "all together, no total field": ["--no-site-field"],
    "all together but the drift": ["--offset-drift-nt", "0"],
    "all together but the drift, no total field": ["--offset-drift-nt", "0", "--no-site-field"],
    "all together but the curvature": ["--temp-quadratic-ppm", "0", "--temp-quadratic-offset-nt", "0"],
    "all together but the curvature and the drift": ["--temp-quadratic-ppm", "0", "--temp-quadratic-offset-nt", "0", "--offset-drift-nt", "0"],
    "all together but the curvature and the drift with equal core lags": ["--temp-quadratic-ppm", "0", "--temp-quadratic-offset-nt", "0", "--offset-drift-nt", "0", "--core-lag-spread", "0"],
    "all together but the curvature and the drift with heads alike": ["--temp-quadratic-ppm", "0", "--temp-quadratic-offset-nt", "0", "--offset-drift-nt", "0", "--heads-alike"],
    "all together but temperature": ["--temp-scale-ppm", "0", "--temp-offset-nt", "0", "--temp-quadratic-ppm", "0", "--temp-quadratic-offset-nt", "0"],
    "all together, heads without temperature sensors": ["--no-temperature-log"],
    # What an instrument may do that the solver's model does not: sensors that read to a
    # tenth of a degree (many do), a core that follows its housing through three stages
    # rather than one (the same mean delay, a later and steeper start).
    "all together with sensors that read to 0.1 degC": ["--temp-resolution-c", "0.1"],
    "all together with cores lagging in three stages": ["--core-stages", "3"],
    # The calibration flight an hour long (ROW_FLIGHT), whole and thinned by the solver.
    "all together, an hour's flight": [],
    "all together, an hour's flight thinned to a quarter": [],
    # A calibration flight of small swings (ROW_FLIGHT: banks of a third), whose body z field
    # hardly changes: the direction it does not excite comes from the ground (issue 18).
    "all together but temperature with the flight's swings a third": ["--temp-scale-ppm", "0", "--temp-offset-nt", "0", "--temp-quadratic-ppm", "0", "--temp-quadratic-offset-nt", "0"],
    "all together with the flight's swings a third": [],
    # The ground rotation begun as the bird comes out of the shade at the survey's temperature
    # (ROW_GROUND), warming in the sun as usual: the calibrated range then holds the survey's.
    "all together with the ground rotation begun at the survey's temperature": [],
    # Each head's terms measured in a thermal chamber (ROW_CHAMBER) and given to the solver
    # (`--head-terms`): the split between a pair's heads that the logs hardly see.
    "all together with each head's terms measured to 2 ppm and 0.02 nT per degC": [],
    "all together with each head's terms measured to 5 ppm and 0.05 nT per degC": [],
    "all together with each head's terms measured to 2 ppm and 0.02 nT per degC, its core's lag to 5 s": [],
    "all together with each head's terms measured to 1 ppm and 0.01 nT per degC": [],
    "all together with each head's terms measured to 1 ppm and 0.01 nT per degC, its core's lag to 1 s": [],
}
# Simulate options of a row's calibration flight alone.
ROW_FLIGHT = {
    "all together, an hour's flight": ["--duration-s", "3600"],
    "all together, an hour's flight thinned to a quarter": ["--duration-s", "3600"],
    "all together but temperature with the flight's swings a third": ["--motion-scale", "0.3"],
    "all together with the flight's swings a third": ["--motion-scale", "0.3"],
}
# Simulate options of a row's calibration ground rotation alone.
ROW_GROUND = {
    "all together with the ground rotation begun at the survey's temperature": ["--head-temp-c", "10.5"],
}
# A thermal chamber's measurement of each head's terms (scale sd relative per degree, offset sd
# nT per degree, and the core's lag sd in s where it measured that too): the slope of each axis
# over -10..40 degC, at its middle, with the chamber's error drawn per instrument; the solver
# gets it as `--head-terms`.
ROW_CHAMBER = {
    "all together with each head's terms measured to 2 ppm and 0.02 nT per degC": (2e-6, 0.02, None),
    "all together with each head's terms measured to 5 ppm and 0.05 nT per degC": (5e-6, 0.05, None),
    "all together with each head's terms measured to 2 ppm and 0.02 nT per degC, its core's lag to 5 s": (2e-6, 0.02, 5.0),
    "all together with each head's terms measured to 1 ppm and 0.01 nT per degC": (1e-6, 0.01, None),
    "all together with each head's terms measured to 1 ppm and 0.01 nT per degC, its core's lag to 1 s": (1e-6, 0.01, 1.0),
}
CHAMBER_MIDDLE_C = 15.0


def chamber_sheet(flight_truth, sd, seed):
    """The head-terms file a thermal chamber gives of the instrument (docs/FORMATS.md)."""
    import random
    rng = random.Random(7919 * seed + 17)
    s_sd, o_sd, lag_sd = sd
    heads = []
    for i, th in enumerate(flight_truth["thermal"]):
        a, b = linear_at(th, CHAMBER_MIDDLE_C, flight_truth["fluxgates"][i]["offset_nT"])
        heads.append({
            "head": i,
            "scale_per_C": [v + rng.gauss(0.0, s_sd) for v in a],
            "scale_per_C_sigma": [s_sd] * 3,
            "offset_nT_per_C": [v + rng.gauss(0.0, o_sd) for v in b],
            "offset_nT_per_C_sigma": [o_sd] * 3,
        })
    # (The lags' errors from a stream of their own: a row with lags has the same terms' errors
    # as the row without.)
    lag_rng = random.Random(7919 * seed + 29)
    for i, th in enumerate(flight_truth["thermal"]):
        if lag_sd is not None:
            heads[i]["core_lag_s"] = max(0.0, th["core_lag_s"] + lag_rng.gauss(0.0, lag_sd))
    return {"format": "gradcal.head-terms", "version": 1, "heads": heads}


# Solver options a row needs (what the operator would know and say).
ROW_SOLVER = {
    "baselines off up to 1 mm": ["--baseline-sd-mm", "0.6"],
    # 144,000 samples kept as one run of 1024 in four (about 36,000, as many as the others').
    "all together, an hour's flight thinned to a quarter": ["--max-log-samples", "40000"],
}


def run(cmd):
    r = subprocess.run(cmd, capture_output=True, text=True)
    return r.returncode, r.stdout, r.stderr


def mat_inv(m):
    a, b, c = m[0]
    d, e, f = m[1]
    g, h, i = m[2]
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    return [
        [(e * i - f * h) / det, (c * h - b * i) / det, (b * f - c * e) / det],
        [(f * g - d * i) / det, (a * i - c * g) / det, (c * d - a * f) / det],
        [(d * h - e * g) / det, (b * g - a * h) / det, (a * e - b * d) / det],
    ]


def mat_mul(a, b):
    return [[sum(a[r][k] * b[k][c] for k in range(3)) for c in range(3)] for r in range(3)]


def mat_vec(a, v):
    return [sum(a[r][k] * v[k] for k in range(3)) for r in range(3)]


def offset_change_truth(flight, ground):
    """The body-fixed gradient offset the ground adds since the flight, corrected frame, nT/m."""
    out = []
    for v, (n, m), key in [(0, (0, 2), "x"), (1, (1, 3), "z")]:
        delta = [
            [ground["mean_offset_nT"][i][a] - flight["mean_offset_nT"][i][a] for a in range(3)]
            for i in range(4)
        ]
        an = ground["fluxgates"][n]["matrix"]
        am = ground["fluxgates"][m]["matrix"]
        c = mat_mul(an, mat_inv(am))
        cm = mat_vec(c, delta[m])
        raw = [(delta[n][a] - cm[a]) / 0.1 for a in range(3)]
        out += mat_vec(ground["mixing"][key], raw)
    return out


def rms_ratios(apply_csv, truth_tensor=None, window=None):
    """Per-component RMS / floor of the corrected output, against the truth tensor if given,
    over the samples with time in `window` (start, end) if given."""
    index = None
    if truth_tensor is not None:
        index = {round(t, 4): k for k, t in enumerate(truth_tensor["t_s"])}
    sums = [0.0] * 6
    n = 0
    with open(apply_csv) as f:
        for row in csv.DictReader(f):
            t = float(row["t_s"])
            if window and not window[0] <= t <= window[1]:
                continue
            values = [float(row[c]) for c in COMPONENTS]
            if index is not None:
                k = index.get(round(float(row["t_s"]), 4))
                if k is None:
                    continue
                values = [v - truth_tensor["finite_difference"][c][k] for v, c in zip(values, COMPONENTS)]
            for i, v in enumerate(values):
                sums[i] += v * v
            n += 1
    if n == 0:
        return None
    return [math.sqrt(s / n) / FLOOR for s in sums]


DATASHEET_C = 20.0


def scale_change(th, c):
    d = c - DATASHEET_C
    return [th["scale_per_c"][a] * d + th["scale_per_c2"][a] * d * d for a in range(3)]


def offset_change(th, c):
    d = c - DATASHEET_C
    return [th["offset_nT_per_C"][a] * d + th["offset_nT_per_C2"][a] * d * d for a in range(3)]


def linear_at(th, reference, offset):
    """What a linear model at `reference` sees of a head's behaviour, per axis: (scale per degree
    relative to the scale there, offset per degree net of the scale's share of the offset)."""
    h = 0.01
    s0, sp, sm = scale_change(th, reference), scale_change(th, reference + h), scale_change(th, reference - h)
    o0, op, om = offset_change(th, reference), offset_change(th, reference + h), offset_change(th, reference - h)
    a = [(sp[i] - sm[i]) / (2 * h) / (1 + s0[i]) for i in range(3)]
    b = [(op[i] - om[i]) / (2 * h) - a[i] * (offset[i] + o0[i]) for i in range(3)]
    return a, b


def matrix_at(truth, i, c):
    m = truth["fluxgates"][i]["matrix"]
    th = truth.get("thermal") or []
    s = scale_change(th[i], c) if th else [0.0] * 3
    return [[m[r][k] * (1 + s[r]) for k in range(3)] for r in range(3)]


def joint_pairs(joint, flight_truth):
    """(value, sigma, truth) of the static rows the flight and the ground gave together, and of
    each head's temperature terms."""
    if not joint:
        return []
    out = []
    t = joint.get("temperature")
    reference = t["reference_C"] if t else DATASHEET_C
    if t:
        for h in t["heads"]:
            i = h["head"]
            a, b = linear_at(flight_truth["thermal"][i], reference, flight_truth["fluxgates"][i]["offset_nT"])
            for k in range(3):
                out.append((h["scale_per_C"][k], h["scale_per_C_sigma"][k], a[k]))
                out.append((h["offset_nT_per_C"][k], h["offset_nT_per_C_sigma"][k], b[k]))
    for comp in joint["components"]:
        c = COMPONENTS.index(comp["component"])
        n, m = [(0, 2), (1, 3)][c // 3]
        row = mat_mul(matrix_at(flight_truth, n, reference), mat_inv(matrix_at(flight_truth, m, reference)))[c % 3]
        for a in range(3):
            out.append((comp["m_static"][a], comp["m_static_sigma"][a], row[a]))
    return out


def coverage(coeffs, flight_truth, ground_truth, label=""):
    """(within 3 sigma, total) over the exported coefficients with a sigma."""
    q = coeffs.get("quality", {})
    pairs = []
    ft = q.get("full_tensor")
    if ft:
        for key in ["x", "z"]:
            for r in range(3):
                for c in range(3):
                    pairs.append((ft["mixing"][key][r][c], ft["sigma"][key][r][c], ground_truth["mixing"][key][r][c]))
    else:
        for s in q["stage2"]["scales"]:
            pairs.append((s["p"], s["sigma"], ground_truth["p"][s["component"]]))
    oc = q.get("offset_change")
    if oc:
        truth = offset_change_truth(flight_truth, ground_truth)
        for o, t in zip(oc, truth):
            pairs.append((o["nT_m"], o["sigma"], t))
    pairs += joint_pairs(q.get("joint"), flight_truth)
    if os.environ.get("ACCURACY_VERBOSE"):
        for k, (v, s, t) in enumerate(pairs):
            if abs(v - t) > 3 * s:
                print(f"    {label} coefficient {k}: {v:.6f} truth {t:.6f} sigma {s:.2e} ({(v - t) / s:+.1f})", file=sys.stderr)
    inside = sum(1 for v, s, t in pairs if abs(v - t) <= 3 * s)
    z = [(v - t) / s for v, s, t in pairs if s > 0]
    worst = max((abs(x) for x in z), default=float("nan"))
    return inside, len(pairs), worst, sum(x * x for x in z)


def one(args):
    sim, solver, row, opts, solver_opts, seed, workdir = args
    d = tempfile.mkdtemp(dir=workdir)
    p = lambda name: os.path.join(d, name)
    logs = [
        (["flight", "--seed", str(seed), *ROW_FLIGHT.get(row, [])], "f.mcap"),
        (["ground", "--seed", str(seed), *ROW_GROUND.get(row, [])], "g.mcap"),
        (["flight", "--seed", str(seed), "--trajectory-seed", str(1000 + seed), "--duration-s", "600", "--survey-conditions"], "hf.mcap"),
        (["ground", "--seed", str(seed), "--site", str(100 + seed), "--trajectory-seed", str(200 + seed), "--survey-conditions"], "hs.mcap"),
        # The same held-out flight with its heads steady at 11 degC: the cores at their sensors,
        # so what SPEC 4's formula (the sensors' temperature) cannot follow is not in it.
        (["flight", "--seed", str(seed), "--trajectory-seed", str(1000 + seed), "--duration-s", "600", "--survey-conditions", "--head-temp-c", "11", "--head-env-c", "11"], "hq.mcap"),
        # The same warming flight again, its sensors reading the cores: the same samples.
        (["flight", "--seed", str(seed), "--trajectory-seed", str(1000 + seed), "--duration-s", "600", "--survey-conditions", "--sensors-read-cores"], "hc.mcap"),
    ]
    for what, name in logs:
        code, _, err = run([sim, "simulate", *what, *opts, "--out", p(name)])
        if code:
            return row, seed, {"error": "simulate: " + err.strip()}
    if row in ROW_CHAMBER:
        with open(p("chamber.json"), "w") as f:
            json.dump(chamber_sheet(json.load(open(p("f.truth.json"))), ROW_CHAMBER[row], seed), f)
        solver_opts = [*solver_opts, "--head-terms", p("chamber.json")]
    code, out, err = run([solver, "--batch", "--flight", p("f.mcap"), "--ground", p("g.mcap"), "--out", p("c.json"), *solver_opts])
    if code:
        return row, seed, {"error": err.strip().splitlines()[-1] if err.strip() else "exit %d" % code}
    res = {}
    for log, key in [("hf.mcap", "air"), ("hc.mcap", "cores"), ("hq.mcap", "steady"), ("hs.mcap", "site")]:
        code, _, err = run([solver, "apply", "--coeffs", p("c.json"), "--in", p(log), "--out", p(log + ".csv")])
        if code:
            return row, seed, {"error": "apply: " + err.strip()}
        truth = None
        if key == "site":
            truth = json.load(open(p("hs.truth.json")))["tensor"]
        # At altitude: the held-out flight climbs for 75 s and descends in its last 75 s.
        window = None if key == "site" else (1000.0 + 100.0, 1000.0 + 500.0)
        res[key] = rms_ratios(p(log + ".csv"), truth, window)
    coeffs = json.load(open(p("c.json")))
    # The file's own sigma of the survey's error (its offset, static row and temperature terms),
    # per component.
    joint = coeffs.get("quality", {}).get("joint") or {}
    by_name = {c["component"]: c.get("survey_sigma_nt_m") for c in joint.get("components", [])}
    res["survey_sigma"] = [by_name.get(c) for c in COMPONENTS]
    res["cover"] = coverage(coeffs, json.load(open(p("f.truth.json"))), json.load(open(p("g.truth.json"))), f"{row} seed {seed}")
    for f in os.listdir(d):
        os.remove(os.path.join(d, f))
    os.rmdir(d)
    return row, seed, res


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--gradcal", default="target/release/gradcal", help="binary that simulates")
    ap.add_argument("--solver", help="binary that calibrates [default: --gradcal]")
    ap.add_argument("--instruments", type=int, default=4, help="instruments per row")
    ap.add_argument("--all-instruments", type=int, default=30, help="instruments of the 'all together' rows")
    ap.add_argument("--rows", default="", help="row name prefixes, or whole names ending in '$', separated by commas without a space after them (row names hold ', ') [default: every row]")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--solver-option", action="append", default=[], help="extra option for --batch")
    ap.add_argument("--plain", action="store_true", help="no per-row solver options (for solvers that lack them)")
    a = ap.parse_args()
    solver = a.solver or a.gradcal
    # Row names hold ", " themselves: only a comma not followed by a space separates two.
    wanted = [x.strip() for x in re.split(r",(?! )", a.rows) if x.strip()]
    def chosen(r, x):
        return r == x[:-1] if x.endswith("$") else r.startswith(x)

    rows = [r for r in ROWS if not wanted or any(chosen(r, x) for x in wanted)]
    work = tempfile.mkdtemp(prefix="gradcal-accuracy-")
    tasks = []
    for row in rows:
        count = a.all_instruments if row.startswith("all together") else a.instruments
        for seed in range(1, count + 1):
            row_options = [] if a.plain else ROW_SOLVER.get(row, [])
            tasks.append((a.gradcal, solver, row, ROWS[row], row_options + a.solver_option, seed, work))
    results = {r: [] for r in rows}
    with concurrent.futures.ThreadPoolExecutor(max_workers=a.jobs) as ex:
        for row, seed, res in ex.map(one, tasks):
            results[row].append((seed, res))
            if os.environ.get("ACCURACY_VERBOSE") and "error" not in res:
                print(f"  {row} seed {seed}: air {' '.join('%.3f' % x for x in res['air'])} cores {' '.join('%.3f' % x for x in res['cores'])} steady {' '.join('%.3f' % x for x in res['steady'])} site {' '.join('%.2f' % x for x in res['site'])}", file=sys.stderr)
            if "error" in res:
                print(f"  {row}, seed {seed}: {res['error']}", file=sys.stderr)
    print(f"solver: {solver}")
    print("| effect | instruments | refused | held-out air / floor (median of worst, worst) | the same, sensors reading the cores | the same, heads steady | held-out site / floor (median of worst, worst) | within 3 sigma | rms error / sigma | worst error / sigma |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for row in rows:
        ok = [r for _, r in results[row] if "error" not in r]
        refused = len(results[row]) - len(ok)
        if not ok:
            print(f"| {row} | {len(results[row])} | {refused} | - | - | - | - | - | - | - |")
            continue
        air_worst = sorted(max(r["air"]) for r in ok)
        cores_worst = sorted(max(r["cores"]) for r in ok)
        steady_worst = sorted(max(r["steady"]) for r in ok)
        site_worst = sorted(max(r["site"]) for r in ok)
        median = site_worst[len(site_worst) // 2]
        inside = sum(r["cover"][0] for r in ok)
        total = sum(r["cover"][1] for r in ok)
        worst_z = max(r["cover"][2] for r in ok)
        rms_z = math.sqrt(sum(r["cover"][3] for r in ok) / total)
        print(f"| {row} | {len(results[row])} | {refused} | {air_worst[len(air_worst) // 2]:.3f}, {air_worst[-1]:.3f} | {cores_worst[len(cores_worst) // 2]:.3f}, {cores_worst[-1]:.3f} | {steady_worst[len(steady_worst) // 2]:.3f}, {steady_worst[-1]:.3f} | {median:.2f}, {site_worst[-1]:.2f} | {100.0 * inside / total:.1f} % of {total} | {rms_z:.2f} | {worst_z:.1f} |")
    # The held-out air's error beyond the floor against the file's survey sigma
    # (quality.joint.components[].survey_sigma_nt_m), where the file has it.
    for row in rows:
        pairs = [
            (math.sqrt(max(0.0, a * a - 1.0)) * FLOOR, s)
            for _, r in results[row] if "error" not in r
            for a, s in zip(r["air"], r.get("survey_sigma", []))
            if s
        ]
        if pairs:
            inside = sum(1 for e, s in pairs if e <= 3.0 * s)
            ratio = sorted(e / s for e, s in pairs)
            print(f"{row}: held-out air beyond the floor within 3 of the file's survey sigma in {inside} of {len(pairs)} components (median error / sigma {ratio[len(ratio) // 2]:.2f}, worst {ratio[-1]:.2f})")


if __name__ == "__main__":
    main()
