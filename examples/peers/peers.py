#!/usr/bin/env python3
"""Peers side by side: runs a peer's comparable scene and ecsph's at the same particle count,
in one run on one machine, and prints the ratio.

    python3 examples/peers/peers.py [--nx 50] [--t-end 0.5] [--threads 1]

Peers are optional: each is skipped with a notice when it is not installed. Nothing here is a
test dependency.

- PySPH (``pip install pysph``; builds from source, needs Cython and a C compiler): its
  Taylor-Green example (``pysph run taylor_green``) with the EDAC scheme against ecsph's
  ``taylor_green`` example (MCG, particle shifting A = 12) at the same nx, Re = 100, t_end.
  Wall time to solution and L1 error for both.
- SPlisHSPlasH (``pip install pysplishsplash``) and salva2d (crates.io) are not scripted
  here: neither ships a 2D periodic Taylor-Green scene, so a comparison would measure a
  different scene; their published speeds on this machine type are in BENCHMARKS.md.

Output: one ``RESULT case=peer ...`` line per comparison made.
"""

import argparse
import importlib.util
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def run_ecsph(nx, t_end, threads, out):
    cmd = [
        "cargo", "run", "--release", "--quiet", "--example", "taylor_green", "--",
        "--nx", str(nx), "--t-end", str(t_end), "--threads", str(threads),
        "--shifting", "12", "--rows", "4", "--out", str(out),
    ]
    # Build first, so the timing below is the run alone.
    subprocess.run(["cargo", "build", "--release", "--quiet", "--example", "taylor_green"],
                   cwd=ROOT, check=True)
    start = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True, text=True)
    wall = time.perf_counter() - start
    line = next(l for l in proc.stdout.splitlines() if l.startswith("RESULT case=taylor_green"))
    l1 = float(re.search(r"l1=(\S+)", line).group(1))
    return wall, l1


def run_pysph(nx, t_end, threads, out):
    exe = shutil.which("pysph")
    cmd = [exe] if exe else [sys.executable, "-m", "pysph.tools.cli"]
    cmd += ["run", "taylor_green", "--scheme", "edac", "--nx", str(nx), "--tf", str(t_end),
            "--re", "100", "-d", str(out), "--disable-output"]
    if threads > 1:
        cmd += ["--openmp"]
    start = time.perf_counter()
    proc = subprocess.run(cmd, check=True, capture_output=True, text=True)
    wall = time.perf_counter() - start
    # PySPH's post-processing writes results.npz with the L1 error history.
    l1 = float("nan")
    try:
        import numpy as np
        res = next(Path(out).rglob("results.npz"), None)
        if res is not None:
            l1 = float(np.load(res)["l1"][-1])
    except Exception as e:  # the timing is still worth reporting
        print(f"# could not read PySPH's L1: {e}", file=sys.stderr)
    return wall, l1


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--nx", type=int, default=50)
    ap.add_argument("--t-end", type=float, default=0.5)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    made = 0
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if importlib.util.find_spec("pysph") is None:
            print("# PySPH is not installed (pip install pysph): skipped")
        else:
            peer_wall, peer_l1 = run_pysph(args.nx, args.t_end, args.threads, tmp / "pysph")
            wall, l1 = run_ecsph(args.nx, args.t_end, args.threads, tmp / "ecsph")
            print(f"# Taylor-Green nx = {args.nx}, t = {args.t_end}, {args.threads} thread(s):"
                  f" PySPH edac {peer_wall:.2f} s (L1 {peer_l1:.4f}), ecsph {wall:.2f} s (L1 {l1:.4f})")
            print(f"RESULT case=peer peer=pysph_edac scene=taylor_green nx={args.nx} t_end={args.t_end} "
                  f"threads={args.threads} peer_wall_s={peer_wall:.3f} ecsph_wall_s={wall:.3f} "
                  f"speedup={peer_wall / wall:.2f} peer_l1={peer_l1:.4f} ecsph_l1={l1:.4f}")
            made += 1
        for name, module in [("SPlisHSPlasH", "pysplishsplash")]:
            state = "installed" if importlib.util.find_spec(module) else "not installed"
            print(f"# {name} ({state}): not scripted, no comparable 2D periodic scene")
        print("# salva2d: not scripted, no comparable 2D periodic scene")
    if made == 0:
        print("# no peer ran")


if __name__ == "__main__":
    main()
