#!/usr/bin/env python3
"""OpenCV StereoBM baseline on the project's stereo pairs (tests/data/stereo).

For every pair of the data folder's manifest.json this times OpenCV StereoBM with block size 9
and OpenCV's defaults otherwise (XSOBEL prefilter, textureThreshold 10, uniquenessRatio 15,
no speckle filter), numDisparities = the pair's "ndisp", on 8-bit grey images
(cv2.COLOR_BGR2GRAY), and scores its output against the ground truth (GT).

Timing: for each thread count T (cv2.setNumThreads(T)), the median wall time of --repeats
calls of matcher.compute(L, R) alone, after --warmup calls. Decoding, colour conversion and
scoring are not timed.

Scores, over the evaluation region (known GT inside the manifest's eval_mask, == 255, or all
known GT when the pair has none); the same definitions as services/stereo/src/eval.rs:
  invalid_pct       region pixels without an estimate (OpenCV returns -16 there);
  bad1_pct/bad2_pct estimated region pixels with |d - gt| > 1 / > 2 px;
  bad2_inv_bad_pct  > 2 px or no estimate, over the whole region;
  mae_px            mean |d - gt| over estimated region pixels.

--numpy-sad adds "numpy-SAD9": plain 9x9 SAD on raw grey levels, winner-take-all over
d in [0, ndisp), ties to the smaller d, the window inside both images (so d <= x - 4 near the
left border), no estimate within 4 px of the border. It is the oracle for the Rust matcher's
MatcherConfig::plain(). It is slow (about 0.1-0.2 s a pair) and single-threaded.

--serve: for interleaving with another matcher's timing (stereo-eval does this). The pairs
are loaded and nothing is timed until a line "time PAIR THREADS N" arrives on stdin; each
such line is answered on stdout by one JSON line {"ms": [...]} with the times of N calls at
THREADS threads (after no warm-up: the caller interleaves its own). An unknown pair, a bad
line or N < 1 is answered by {"error": "..."}; end of input ends the script.

Output: one JSON document (to stdout, or to --json FILE) with the machine, the settings and,
per pair and method, ms by thread count and the scores. Progress goes to stderr.

Usage:
  python scripts/opencv_baseline.py [--data tests/data/stereo] [--pairs teddy,cones]
      [--threads 1,2] [--repeats 20] [--warmup 2] [--numpy-sad] [--json OUT]
      [--dump-dir DIR]   (also writes each disparity map as DIR/<pair>.<method>.pfm, +inf = none)
      [--quiet]          (no progress on stderr)
      [--serve]          (time on request, see above)
Set up OpenCV with scripts/setup-opencv-venv.sh.
"""

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parent.parent
DEFAULT_DATA = REPO / "tests" / "data" / "stereo"


QUIET = False


def log(msg):
    if not QUIET:
        print(msg, file=sys.stderr, flush=True)


def read_pfm(path):
    """One-channel PFM -> float32 array, top row first (the file stores rows bottom-up)."""
    with open(path, "rb") as f:
        data = f.read()
    tokens = []
    pos = 0
    while len(tokens) < 4:
        while pos < len(data) and data[pos:pos + 1].isspace():
            pos += 1
        start = pos
        while pos < len(data) and not data[pos:pos + 1].isspace():
            pos += 1
        if start == pos:
            raise ValueError(f"{path}: PFM header ends early")
        tokens.append(data[start:pos])
    magic, w, h, scale = tokens[0], int(tokens[1]), int(tokens[2]), float(tokens[3])
    if magic != b"Pf":
        raise ValueError(f"{path}: PFM magic {magic!r}, expected b'Pf'")
    if scale == 0:
        raise ValueError(f"{path}: PFM scale 0")
    body = data[pos + 1:]
    if len(body) != w * h * 4:
        raise ValueError(f"{path}: {len(body)} data bytes, expected {w * h * 4}")
    a = np.frombuffer(body, dtype="<f4" if scale < 0 else ">f4").reshape(h, w)
    return np.ascontiguousarray(a[::-1]).astype(np.float32)


def write_pfm(path, a):
    h, w = a.shape
    with open(path, "wb") as f:
        f.write(f"Pf\n{w} {h}\n-1.0\n".encode())
        f.write(np.ascontiguousarray(a[::-1], dtype="<f4").tobytes())


def read_grey(path):
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise FileNotFoundError(path)
    return img


def load(entry, root):
    """Grey left/right (uint8), GT in px (NaN = unknown), evaluation region (bool)."""
    imgs = []
    for key in ("left", "right"):
        bgr = cv2.imread(str(root / entry[key]), cv2.IMREAD_COLOR)
        if bgr is None:
            raise FileNotFoundError(root / entry[key])
        imgs.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY))
    left, right = imgs
    if entry["gt_format"] == "pfm":
        gt = read_pfm(root / entry["gt"])
        known = np.isfinite(gt)
        gt = gt / np.float32(entry["gt_scale"])
    elif entry["gt_format"] == "png8":
        raw = read_grey(root / entry["gt"])
        known = raw != int(entry["gt_invalid"])
        gt = raw.astype(np.float32) / np.float32(entry["gt_scale"])
    else:
        raise ValueError(f"{entry['name']}: unknown gt_format {entry['gt_format']!r}")
    gt = np.where(known, gt, np.nan).astype(np.float32)
    region = known.copy()
    name = entry.get("eval_mask")
    if name:
        region &= read_grey(root / entry["masks"][name]) == 255
    h, w = left.shape
    for what, a in (("right", right), ("gt", gt), ("mask", region)):
        if a.shape != (h, w) or (w, h) != (entry["width"], entry["height"]):
            raise ValueError(f"{entry['name']}: {what} is {a.shape[::-1]}, "
                             f"expected {entry['width']}x{entry['height']}")
    return left, right, gt, region, name or "all-valid-GT"


def score(disp, has_estimate, gt, region):
    """The baseline's metrics; disp in px (float32)."""
    n = int(region.sum())
    est = region & has_estimate
    ne = int(est.sum())
    err = np.abs(disp[est] - gt[est])
    b1 = int((err > 1.0).sum())
    b2 = int((err > 2.0).sum())
    nan = None  # JSON has no NaN: "no estimated pixel" is null
    return dict(
        bad1_pct=100.0 * b1 / ne if ne else nan,
        bad2_pct=100.0 * b2 / ne if ne else nan,
        invalid_pct=100.0 * (1.0 - ne / n),
        bad2_inv_bad_pct=100.0 * (b2 + n - ne) / n,
        mae_px=float(err.astype(np.float64).mean()) if ne else nan,
        eval_px=n,
        est_px=ne,
    )


def bm9(ndisp):
    return cv2.StereoBM_create(numDisparities=ndisp, blockSize=9)


def bm_output(disp16):
    """StereoBM's int16 output, 4 fractional bits, -16 = no estimate -> (px, has_estimate)."""
    return disp16.astype(np.float32) / 16.0, disp16 >= 0


def sad9(left, right, ndisp, bs=9):
    """Plain SAD + winner-take-all (see the module docs); returns (px, has_estimate)."""
    h, w = left.shape
    r = bs // 2
    li = left.astype(np.int32)
    ri = right.astype(np.int32)
    best = np.full((h, w), np.iinfo(np.int32).max, np.int32)
    arg = np.full((h, w), -1, np.int32)
    for d in range(ndisp):
        if d + bs > w:
            break
        diff = np.abs(li[:, d:] - ri[:, :w - d])  # column j is left x = d + j
        s = np.zeros((h + 1, w - d + 1), np.int32)
        s[1:, 1:] = diff.cumsum(axis=0).cumsum(axis=1)
        box = s[bs:, bs:] - s[:-bs, bs:] - s[bs:, :-bs] + s[:-bs, :-bs]  # centres y in [r, h-r)
        sub_best = best[r:h - r, d + r:w - r]
        sub_arg = arg[r:h - r, d + r:w - r]
        better = box < sub_best  # strict: ties keep the smaller d
        sub_best[better] = box[better]
        sub_arg[better] = d
    return arg.astype(np.float32), arg >= 0


def timed(fn, repeats, warmup):
    out = None
    for _ in range(warmup):
        out = fn()
    times_ms = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times_ms.append((time.perf_counter() - t0) * 1e3)
    return out, times_ms


def machine():
    cpu = platform.processor()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), cpu)
    except OSError:
        pass
    return dict(cpu=cpu, logical_cpus=os.cpu_count(), platform=platform.platform(),
                python=platform.python_version(), numpy=np.__version__, opencv=cv2.__version__,
                opencv_cpus=cv2.getNumberOfCPUs(), loadavg_start=list(os.getloadavg()))


def serve(entries, data):
    """Answers "time PAIR THREADS N" lines on stdin with {"ms": [...]} (see --serve)."""
    pairs = {}
    for e in entries:
        left, right, _, _, _ = load(e, data)
        pairs[e["name"]] = (left, right, bm9(int(e["ndisp"])))
    for line in sys.stdin:
        words = line.split()
        if not words:
            continue
        try:
            if len(words) != 4 or words[0] != "time":
                raise ValueError(f"expected 'time PAIR THREADS N', got {line.strip()!r}")
            name, threads, n = words[1], int(words[2]), int(words[3])
            if name not in pairs:
                raise ValueError(f"unknown pair {name!r}; loaded: {sorted(pairs)}")
            if threads < 1 or n < 1:
                raise ValueError(f"THREADS and N must be >= 1, got {threads} and {n}")
            left, right, matcher = pairs[name]
            cv2.setNumThreads(threads)
            _, times_ms = timed(lambda: matcher.compute(left, right), n, 0)
            reply = dict(ms=times_ms)
        except ValueError as err:
            reply = dict(error=str(err))
        sys.stdout.write(json.dumps(reply) + "\n")
        sys.stdout.flush()
    return 0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--pairs", default="", help="comma-separated pair names (default: all)")
    ap.add_argument("--threads", default="1,2", help="comma-separated OpenCV thread counts")
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--numpy-sad", action="store_true", help="also run the numpy SAD9 oracle")
    ap.add_argument("--json", type=Path, default=None, help="write JSON here instead of stdout")
    ap.add_argument("--dump-dir", type=Path, default=None)
    ap.add_argument("--quiet", action="store_true", help="no progress on stderr")
    ap.add_argument("--serve", action="store_true",
                    help='time on request: answer each stdin line "time PAIR THREADS N"')
    args = ap.parse_args(argv)
    global QUIET
    QUIET = args.quiet
    if args.repeats < 1 or args.warmup < 0:
        ap.error("--repeats must be >= 1 and --warmup >= 0")
    try:
        threads = [int(t) for t in args.threads.split(",") if t.strip()]
    except ValueError:
        ap.error(f"--threads {args.threads!r} is not a comma-separated list of integers")
    if not threads or min(threads) < 1:
        ap.error("--threads needs thread counts >= 1")

    manifest = json.loads((args.data / "manifest.json").read_text())
    wanted = [p for p in args.pairs.split(",") if p]
    known = [e["name"] for e in manifest["pairs"]]
    unknown = [p for p in wanted if p not in known]
    if unknown:
        ap.error(f"unknown pair(s) {unknown}; the manifest has {known}")
    entries = [e for e in manifest["pairs"] if not wanted or e["name"] in wanted]
    if args.dump_dir:
        args.dump_dir.mkdir(parents=True, exist_ok=True)
    if args.serve:
        return serve(entries, args.data)

    results = []
    for e in entries:
        left, right, gt, region, region_name = load(e, args.data)
        h, w = left.shape
        ndisp = int(e["ndisp"])
        base = dict(pair=e["name"], width=w, height=h, ndisp=ndisp, region=region_name)

        matcher = bm9(ndisp)
        ms, outputs = {}, []
        for t in threads:
            cv2.setNumThreads(t)
            disp16, times_ms = timed(lambda: matcher.compute(left, right), args.repeats,
                                     args.warmup)
            ms[str(t)] = statistics.median(times_ms)
            outputs.append(disp16)
        disp, has = bm_output(outputs[0])
        row = dict(base, method="BM9", ms=ms, **score(disp, has, gt, region),
                   threads_agree=all(np.array_equal(outputs[0], o) for o in outputs[1:]))
        results.append(row)
        log(f"{e['name']:>13} BM9        " + " ".join(f"{t}thr {v:7.2f} ms" for t, v in ms.items())
            + f"  bad2 {row['bad2_pct']:6.2f} %  inv {row['invalid_pct']:5.1f} %")
        if args.dump_dir:
            write_pfm(args.dump_dir / f"{e['name']}.BM9.pfm", np.where(has, disp, np.inf))

        if args.numpy_sad:
            (disp, has), times_ms = timed(lambda: sad9(left, right, ndisp), args.repeats,
                                          min(args.warmup, 1))
            row = dict(base, method="numpy-SAD9", ms={"1": statistics.median(times_ms)},
                       **score(disp, has, gt, region), threads_agree=True)
            results.append(row)
            log(f"{e['name']:>13} numpy-SAD9 1thr {row['ms']['1']:7.2f} ms"
                f"  bad2 {row['bad2_pct']:6.2f} %  inv {row['invalid_pct']:5.1f} %")
            if args.dump_dir:
                write_pfm(args.dump_dir / f"{e['name']}.numpy-SAD9.pfm",
                          np.where(has, disp, np.inf))

    info = machine()
    info["loadavg_end"] = list(os.getloadavg())
    doc = dict(tool="scripts/opencv_baseline.py", machine=info,
               settings=dict(data=str(args.data), threads=threads, repeats=args.repeats,
                             warmup=args.warmup, block_size=9),
               results=results)
    text = json.dumps(doc, indent=1, allow_nan=False)
    if args.json:
        args.json.write_text(text + "\n")
    else:
        sys.stdout.write(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
