#!/usr/bin/env python3
"""A numpy reference of the batch job's work, for issue 21's speed comparison.

What a competent numpy implementation of the paper's method (Sui et al. 2016, issue 9's
solver without temperature) does with the same two logs that `cargo bench --bench pipeline`
reads, timed phase by phase:

1. read each MCAP log (every chunk decompressed, every message's JSON decoded, attitude and
   the heads' temperatures interpolated to the fluxgate samples, gaps found by seq and time);
2. stage 1 on the flight: per component, linear least squares of the pair's difference on both
   fluxgates' static readings, their derivatives of order 1 and 2 (Savitzky-Golay, 7 samples,
   degree 3, per continuous segment) and an offset, over the samples at altitude (the top tenth
   of the altitude range between its 1st and 99th percentiles, and at least its top 50 m,
   gradcal's default selection);
and no more: the paper's stage 2 (the scale factors p from the rotation invariant held
constant) read literally is degenerate on a hand-turned rotation (docs/METHOD.md), and its
work (12,000 ground samples, a few parameters) is a few tens of milliseconds in numpy, under
half a per cent of what is timed here.

It is a reference for *time*, not for accuracy: no temperature terms, no joint fit, no
ground stage, no uncertainties, no glitch search, no thinning (it fits all the flight's
samples at altitude, where gradcal keeps one run in three). gradcal does all of those besides
(docs/METHOD.md).

    pip install numpy zstandard
    python3 tools/reference.py target/bench-data/flight-4h.mcap target/bench-data/ground-5min.mcap

(`cargo bench --bench pipeline` writes those two logs on its first run.) Prints the median of
`--runs` runs (default 3) per phase and in all.
"""

import argparse
import json
import math
import struct
import sys
import time

import numpy as np
import zstandard

MAGIC = b"\x89MCAP0\r\n"
OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_DATA_END = 0x04, 0x05, 0x06, 0x0F


def string(buf, at):
    (n,) = struct.unpack_from("<I", buf, at)
    return buf[at + 4 : at + 4 + n].decode(), at + 4 + n


def records(buf, at, end):
    while at + 9 <= end:
        op = buf[at]
        (n,) = struct.unpack_from("<Q", buf, at + 1)
        yield op, at + 9, n
        at += 9 + n


def read_mcap(path):
    """Every message of the log, decoded, by topic: (log_time_s, body) lists."""
    data = open(path, "rb").read()
    if data[:8] != MAGIC:
        raise SystemExit(f"error: {path} is not MCAP")
    topics = {}
    out = {}
    dctx = zstandard.ZstdDecompressor()

    def walk(buf, at, end):
        for op, body, n in records(buf, at, end):
            if op == OP_CHANNEL:
                (cid,) = struct.unpack_from("<H", buf, body)
                topic, _ = string(buf, body + 4)
                topics[cid] = topic
                out.setdefault(topic, [])
            elif op == OP_MESSAGE:
                cid, _seq, log_time = struct.unpack_from("<HIQ", buf, body)
                out[topics[cid]].append(
                    (log_time * 1e-9, json.loads(bytes(buf[body + 22 : body + n])))
                )
            elif op == OP_CHUNK:
                _s, _e, size, _crc = struct.unpack_from("<QQQI", buf, body)
                compression, at2 = string(buf, body + 28)
                (length,) = struct.unpack_from("<Q", buf, at2)
                raw = buf[at2 + 8 : at2 + 8 + length]
                if compression == "zstd":
                    raw = dctx.decompress(raw, max_output_size=size)
                elif compression:
                    raise SystemExit(f"error: {compression} chunks are not read here")
                walk(raw, 0, len(raw))
            elif op == OP_DATA_END:
                return

    walk(data, 8, len(data))
    return out


def log_arrays(path):
    """Fluxgates (n x 4 x 3), times, attitude (deg) and temperatures at the samples, segments."""
    m = read_mcap(path)
    flux = m.get("/gradiometer/fluxgates", [])
    t = np.array([r[0] for r in flux])
    seq = np.array([r[1]["seq"] for r in flux], dtype=np.int64)
    b = np.array(
        [[[np.nan if v is None else v for v in h] for h in r[1]["b_nT"]] for r in flux],
        dtype=float,
    )
    att = m.get("/ahrs/attitude", [])
    ta = np.array([r[0] for r in att])
    a = np.array([[r[1]["roll_deg"], r[1]["pitch_deg"], r[1]["yaw_deg"]] for r in att])
    attitude = np.column_stack([np.interp(t, ta, a[:, k]) for k in range(3)]) if len(att) else None
    temp = m.get("/gradiometer/temperature", [])
    tt = np.array([r[0] for r in temp])
    tv = np.array(
        [[np.nan if v is None else v for v in r[1]["temp_C"]] for r in temp], dtype=float
    )
    temps = np.column_stack([np.interp(t, tt, tv[:, k]) for k in range(4)]) if len(temp) else None
    alt = None
    pos = m.get("/gnss/position", [])
    if pos:
        tp = np.array([r[0] for r in pos])
        alt = np.interp(t, tp, np.array([r[1]["alt_m"] for r in pos]))
    step = np.median(np.diff(t))
    bad = ~np.isfinite(b).all(axis=(1, 2))
    breaks = (np.diff(seq) != 1) | (np.diff(t) > 1.5 * step)
    cut = np.flatnonzero(breaks) + 1
    bounds = np.concatenate([[0], cut, [len(t)]])
    segments = [(s, e) for s, e in zip(bounds[:-1], bounds[1:]) if e > s]
    return dict(t=t, b=b, attitude=attitude, temps=temps, alt=alt, bad=bad,
                segments=segments, rate=1.0 / step)


def savgol_kernels(window, degree, rate):
    half = window // 2
    x = np.arange(-half, half + 1, dtype=float)
    v = np.vander(x, degree + 1, increasing=True)
    pinv = np.linalg.pinv(v)
    # Row j of pinv gives the j-th coefficient; the j-th derivative is j! c_j rate^j.
    return [pinv[j] * math.factorial(j) * rate**j for j in (1, 2)]


def derivatives(b, segments, kernels, half):
    """D^1 and D^2 of every channel, NaN within half a window of a segment's ends."""
    flat = b.reshape(len(b), -1)
    out = [np.full_like(flat, np.nan) for _ in kernels]
    for s, e in segments:
        if e - s < 2 * half + 1:
            continue
        for d, k in zip(out, kernels):
            # Correlation with the kernel: convolve with it reversed.
            for c in range(flat.shape[1]):
                d[s + half : e - half, c] = np.convolve(flat[s:e, c], k[::-1], mode="valid")
    return [d.reshape(b.shape) for d in out]


PAIRS = {"gxx": (0, 2, 0), "gyx": (0, 2, 1), "gzx": (0, 2, 2),
         "gxz": (1, 3, 0), "gyz": (1, 3, 1), "gzz": (1, 3, 2)}


def stage1(log):
    kernels = savgol_kernels(7, 3, log["rate"])
    d1, d2 = derivatives(log["b"], log["segments"], kernels, 3)
    ok = ~log["bad"] & np.isfinite(d1).all(axis=(1, 2)) & np.isfinite(d2).all(axis=(1, 2))
    if log["alt"] is not None:
        lo, hi = np.quantile(log["alt"], [0.01, 0.99])
        ok &= log["alt"] >= hi - max(0.1 * (hi - lo), 50.0)
    b = log["b"][ok]
    d1, d2 = d1[ok], d2[ok]
    coeffs = {}
    for name, (n, m, u) in PAIRS.items():
        cols = [b[:, n], d1[:, n], d2[:, n], b[:, m], d1[:, m], d2[:, m]]
        a = np.column_stack(cols + [np.ones(len(b))])
        # Fluxgate n's own axis u is the reference: its coefficient is 1 (the paper's form).
        a = np.delete(a, u, axis=1)
        x, *_ = np.linalg.lstsq(a, -b[:, n, u], rcond=None)
        coeffs[name] = (n, m, u, x)
    return coeffs, kernels


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("flight")
    ap.add_argument("ground")
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    phases = {"read flight": [], "read ground": [], "stage 1": [], "total": []}
    for run in range(args.runs):
        t0 = time.perf_counter()
        flight = log_arrays(args.flight)
        t1 = time.perf_counter()
        ground = log_arrays(args.ground)
        t2 = time.perf_counter()
        coeffs, _ = stage1(flight)
        t3 = time.perf_counter()
        for k, v in zip(phases, [t1 - t0, t2 - t1, t3 - t2, t3 - t0]):
            phases[k].append(v)
        print(f"run {run}: {len(flight['t'])} flight samples, {len(ground['t'])} ground, "
              f"{t3 - t0:.2f} s", file=sys.stderr)
    print("numpy reference, median of %d runs: " % args.runs + ", ".join(
        f"{k} {np.median(v) * 1e3:.0f} ms" for k, v in phases.items()))


if __name__ == "__main__":
    main()
