#!/usr/bin/env python3
"""Runs closed-loop scenarios through the launcher again and again, in real time, and
counts what happened: how often each met its criteria, any contact, the smallest
clearance, the stops by reason, and what the camera saw (disparity density, the unknown
share of the distance map).

    ./scripts/repeat-scenario.py --runs 20 plain-dead-end
    ./scripts/repeat-scenario.py --build debug --runs 5 plain-door dim-room

Each run is `target/<build>/freespace run --scenario NAME --quiet --json FILE` from the
repository's root with the default config (build first: `cargo build --release
--workspace --bins`). The runs go one after another. One line per run, then a summary per
scenario; the exit code is 1 when any run touched anything, else 0 (a failed criterion
without contact is counted, not an error: this measures, the tests assert).
"""

import argparse
import collections
import json
import pathlib
import subprocess
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parent.parent


def run_once(binary, scenario, timeout_s):
    with tempfile.TemporaryDirectory() as tmp:
        out = pathlib.Path(tmp) / "verdict.json"
        try:
            proc = subprocess.run(
                [str(binary), "run", "--scenario", scenario, "--quiet", "--json", str(out)],
                cwd=ROOT,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.PIPE,
                timeout=timeout_s,
                text=True,
            )
        except subprocess.TimeoutExpired:
            return None, "timed out"
        if not out.exists():
            return None, f"exit code {proc.returncode}, no verdict: {proc.stderr.strip()[-300:]}"
        return json.loads(out.read_text()), None


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("scenarios", nargs="+", help="scenario names (config/scenarios/NAME.toml)")
    p.add_argument("--runs", type=int, default=5, help="runs per scenario (default 5)")
    p.add_argument("--build", choices=["release", "debug"], default="release")
    p.add_argument("--timeout-s", type=float, default=180.0, help="per run (default 180)")
    args = p.parse_args()
    if args.runs < 1:
        sys.exit("--runs must be at least 1")
    binary = ROOT / "target" / args.build / "freespace"
    if not binary.exists():
        sys.exit(f"{binary} does not exist: cargo build --{args.build} --workspace --bins")
    touched = False
    for name in args.scenarios:
        success, contacts, errors = 0, 0, 0
        clearances, reasons = [], collections.Counter()
        densities, unknowns, stops_at = [], [], []
        for k in range(1, args.runs + 1):
            v, err = run_once(binary, name, args.timeout_s)
            if v is None:
                errors += 1
                print(f"{name} run {k}: {err}", flush=True)
                continue
            r = v["referee"]
            outcome = r["verdict"]["outcome"]
            success += outcome == "success"
            contacts += v["collisions"]
            c = (r.get("min_clearance") or {}).get("distance_m")
            if c is not None:
                clearances.append(c)
            for s in r.get("stops", []):
                if s["t_s"] > 0.5:
                    reasons[s["reason"]] += 1
            seen = v.get("seen", {})
            if seen.get("density_mean") is not None:
                densities.append(seen["density_mean"])
            if seen.get("unknown_share_mean") is not None:
                unknowns.append(seen["unknown_share_mean"])
            why = "" if outcome == "success" else f" ({'; '.join(r['verdict'].get('reasons', []))})"
            stop = r.get("stop_distance_m")
            if stop is not None:
                stops_at.append(stop)
            print(
                f"{name} run {k}: {outcome}{why} | contacts {v['collisions']} | min clearance "
                f"{c if c is None else round(c, 3)} m | stood {stop if stop is None else round(stop, 3)} m "
                f"before the obstacle | restarts {v['restarts']} | "
                f"density {seen.get('density_mean')} | unknown {seen.get('unknown_share_mean')}",
                flush=True,
            )
        touched |= contacts > 0
        mean = lambda xs: sum(xs) / len(xs) if xs else float("nan")
        stood = (
            f"stood {min(stops_at):.3f}-{max(stops_at):.3f} m before the obstacle; "
            if stops_at
            else ""
        )
        print(
            f"== {name}: {success} of {args.runs} met the criteria, {contacts} contact(s), "
            f"{errors} run(s) without a verdict; min clearance "
            f"{min(clearances) if clearances else float('nan'):.3f} m (lowest of the runs); "
            f"{stood}density {100 * mean(densities):.0f} %, unknown {100 * mean(unknowns):.0f} % "
            f"(means); stops after 0.5 s by reason: {dict(reasons)}",
            flush=True,
        )
    sys.exit(1 if touched else 0)


if __name__ == "__main__":
    main()
