#!/usr/bin/env python3
"""Peers side by side: runs a peer's comparable scene and ecsph's at the same particle count,
in one run on one machine, and prints the ratio.

    python3 examples/peers/peers.py [--nx 50] [--t-end 0.5] [--threads 1]
    python3 examples/peers/peers.py --taylor-green-points pysph.csv
    bash examples/peers/install.sh DIR && python3 examples/peers/peers.py --same-size DIR

``--same-size DIR`` (peers installed in DIR by ``install.sh``): each peer's own 2D scene on
1 thread (SPlisHSPlasH 2.19 WCSPH dam break, salva2d 0.11 DFSPH block, PySPH 1.0b2 WCSPH dam
break), then ecsph's full model (``examples/bench/``: periodic box, summation density, EOS,
pressure, MCG, entropy) at the peer's fluid-particle count and neighbour count, alternated
twice (peer, ecsph, peer, ecsph); one line ``RESULT case=peer peer=.. scene=.. n=..
neighbours=.. peer_particle_steps_per_s=.. ecsph_particle_steps_per_s=.. ratio=..
ecsph_lists=..`` per peer and ecsph configuration (means of the two runs; ratio = ecsph /
peer). ``--ecsph-lists`` picks ecsph's pair storage: ``full`` (the default scene's full
neighbour lists), ``half-skin`` (``HalfPairLoops`` and a Verlet skin of 0.1: each pair once,
the list kept between builds; the same physics to round-off) or ``both`` (the default: each
peer run is followed by both, so the three alternate).

Peers are optional: each is skipped with a notice when it is not installed. Nothing here is a
test dependency.

- PySPH (``pip install pysph``; builds from source, needs Cython and a C compiler): its
  Taylor-Green example (``pysph run taylor_green``) with the EDAC scheme against ecsph's
  ``taylor_green`` example (MCG, particle shifting A = 12) at the same nx, Re = 100, t_end.
  Wall time to solution and L1 error for both.
- SPlisHSPlasH (``pip install pysplishsplash``) and salva2d (crates.io) are not scripted
  here: neither ships a 2D periodic Taylor-Green scene, so a comparison would measure a
  different scene; their published speeds on this machine type are in BENCHMARKS.md.

``--taylor-green-points FILE``: PySPH's Taylor-Green runs of the speed-accuracy chart (EDAC at
nx 25, 50, 100 and TVF at nx 50, 1 thread) written as ``label,l1,wall_s`` for
``speed_accuracy --pysph FILE``, so the chart compares both codes on one machine.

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


def run_pysph(nx, t_end, threads, out, scheme="edac"):
    """PySPH's Taylor-Green: (seconds of its setup and run as it reports them, L1 at t_end).

    Output every 100000 steps, i.e. the first and the last snapshot only: its post-processing
    (run after the timed part, not counted) reads them to write ``results.npz`` with the L1
    error history. The time excludes the interpreter's start and that post-processing (plots)."""
    exe = shutil.which("pysph")
    cmd = [exe] if exe else [sys.executable, "-m", "pysph.tools.cli"]
    cmd += ["run", "taylor_green", "--scheme", scheme, "--nx", str(nx), "--tf", str(t_end),
            "--re", "100", "-d", str(out), "--pfreq", "100000"]
    if threads > 1:
        cmd += ["--openmp"]
    start = time.perf_counter()
    proc = subprocess.run(cmd, check=True, capture_output=True, text=True)
    wall = time.perf_counter() - start
    took = re.findall(r"(?:Setup|Run) took: (\S+) secs", proc.stdout)
    if len(took) == 2:
        wall = sum(float(t) for t in took)
    else:
        print("# PySPH's timings not found in its output: wall clock of the whole command",
              file=sys.stderr)
    l1 = float("nan")
    try:
        import numpy as np
        res = next(Path(out).rglob("results.npz"), None)
        if res is not None:
            l1 = float(np.load(res)["l1"][-1])
    except Exception as e:  # the timing is still worth reporting
        print(f"# could not read PySPH's L1: {e}", file=sys.stderr)
    return wall, l1


# Each peer scene: the command (run in DIR), how to read (fluid particles, particle-steps/s)
# from its output, and ecsph's h/dx (Wendland C2, support 2h) for the peer's neighbour count:
# SPlisHSPlasH's support 4 r = 2 dx was measured at about 13 neighbours per fluid particle
# (walls included), and salva's 2 x 2 r is the same geometry, so h/dx = 1.06 (13 on ecsph's
# perturbed lattice; 2 dx would give 10); PySPH's dam break has h = 1.3 dx with a 2h support
# (20 neighbours), as ecsph's default.
def peer_scenes(d):
    gl = subprocess.run(["ldconfig", "-p"], capture_output=True, text=True).stdout
    gl = next((l.split()[-1] for l in gl.splitlines() if "libGLdispatch.so.0 " in l), "")

    def sps(out):
        m = re.search(r"fluid=(\d+).*particle-steps/s=(\S+)", out)
        return int(m.group(1)), float(m.group(2))

    def salva(out):
        m = re.search(r"fluid=(\d+).*fluid-particle-steps/s=(\S+)", out)
        return int(m.group(1)), float(m.group(2))

    def pysph(out):
        import json
        res = json.loads(out.split("PYSPH RESULT ", 1)[1].splitlines()[0])
        return res["fluid_particles"], res["fluid_particle_steps_per_s"]

    return [
        ("splishsplash_wcsph", "dam_break_2d", d / "venv_sps" / "bin" / "python",
         ([str(d / "venv_sps" / "bin" / "python"), str(ROOT / "examples" / "peers" / "bench_sps.py"),
           "0.01", "0.1", "0", "2d"], {"OMP_NUM_THREADS": "1", "LD_PRELOAD": gl}), sps, 1.06),
        ("salva2d_dfsph", "falling_block", d / "salva" / "target" / "release" / "salva",
         ([str(d / "salva" / "target" / "release" / "salva"), "100", "50", "100", "1e-3", "dfsph",
           "artificial"], {"RAYON_NUM_THREADS": "1"}), salva, 1.06),
        ("pysph_wcsph", "dam_break_2d", d / "venv" / "bin" / "python",
         ([str(d / "venv" / "bin" / "python"), str(ROOT / "examples" / "peers" / "pysph_bench.py"),
           str(d / "runs" / "db"), "dam_break_2d", "--tf", "0.2", "--pfreq", "1000000"],
          {"OMP_NUM_THREADS": "1"}), pysph, 1.3),
    ]


# ecsph's pair storage in the same-size runs: the bench's flags for each.
LISTS = {"full": [], "half-skin": ["--half-pairs", "--skin", "0.1"]}


def run_bench(n, h_over_dx, lists="full", steps=200):
    """ecsph's bench scene with about n particles (a square lattice) at h/dx, 1 thread:
    (particles, stored pairs per particle, particle-steps/s). On a full list the stored pairs
    are the neighbours; a half list stores each pair once (and a skin adds the pairs out to
    its radius)."""
    side = max(8, round(n ** 0.5))
    proc = subprocess.run(
        [str(ROOT / "target" / "release" / "examples" / "bench"), "--one", f"2,{side},1",
         "--h-over-dx", f"{h_over_dx}", "--steps", str(steps), *LISTS[lists]],
        check=True, capture_output=True, text=True)
    line = next(l for l in proc.stdout.splitlines() if l.startswith("RESULT case=bench"))
    get = lambda k: float(re.search(rf"\b{k}=(\S+)", line).group(1))
    return int(get("n")), get("neighbours"), get("particle_steps_per_s")


def same_size(d, lists):
    import os
    subprocess.run(["cargo", "build", "--release", "--quiet", "--features", "studies",
                    "--example", "bench"], cwd=ROOT, check=True)
    made = 0
    for peer, scene, exe, (cmd, env), parse, h_over_dx in peer_scenes(d):
        if not Path(exe).exists():
            print(f"# {peer}: not installed in {d} (examples/peers/install.sh): skipped")
            continue
        peer_rates, ours, nbs, n_peer = [], {l: [] for l in lists}, {}, 0
        for _ in range(2):
            p = subprocess.run(cmd, capture_output=True, text=True, cwd=d,
                               env={**os.environ, **env})
            try:
                n_peer, rate = parse(p.stdout)
            except Exception:
                print(f"# {peer} failed: {p.stdout[-500:]} {p.stderr[-500:]}")
                break
            peer_rates.append(rate)
            for l in lists:
                n, nbs[l], r = run_bench(n_peer, h_over_dx, l)
                ours[l].append(r)
        if len(peer_rates) < 2:
            continue
        pm = sum(peer_rates) / 2
        # The scene's neighbour count: a full list's stored pairs per particle.
        nb = nbs["full"] if "full" in nbs else run_bench(n_peer, h_over_dx, "full", steps=2)[1]
        for l in lists:
            om = sum(ours[l]) / 2
            print(f"# {peer} ({scene}, {n_peer} fluid particles): {peer_rates[0]:.3e}, "
                  f"{peer_rates[1]:.3e} particle-steps/s; ecsph ({l} lists) n = {n}, {nb:.1f} "
                  f"neighbours: {ours[l][0]:.3e}, {ours[l][1]:.3e}")
            print(f"RESULT case=peer peer={peer} scene={scene} n={n_peer} neighbours={nb:.1f} "
                  f"peer_particle_steps_per_s={pm:.3e} ecsph_particle_steps_per_s={om:.3e} "
                  f"ratio={om / pm:.2f} ecsph_lists={l.replace('-', '_')}")
        made += 1
    if made == 0:
        print("# no peer ran")


# The speed-accuracy chart's PySPH points (examples/speed_accuracy.rs): EDAC at three
# resolutions and TVF at one, 1 thread, Re = 100, t = 0.5.
TAYLOR_GREEN_POINTS = [("edac", 25), ("edac", 50), ("edac", 100), ("tvf", 50)]


def taylor_green_points(path, t_end):
    if importlib.util.find_spec("pysph") is None:
        sys.exit("PySPH is not installed (pip install pysph; see install.sh)")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for scheme, nx in TAYLOR_GREEN_POINTS:
            wall, l1 = run_pysph(nx, t_end, 1, Path(tmp) / f"{scheme}_{nx}", scheme)
            label = f"PySPH {scheme} nx={nx}"
            print(f"RESULT case=pysph_taylor_green scheme={scheme} nx={nx} t_end={t_end} "
                  f"threads=1 wall_s={wall:.3f} l1={l1:.4f}", flush=True)
            rows.append(f"{label},{l1:.6g},{wall:.4g}")
    path.write_text("label,l1,wall_s\n" + "\n".join(rows) + "\n")
    print(f"# wrote {path} (speed_accuracy --pysph {path})")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--nx", type=int, default=50)
    ap.add_argument("--t-end", type=float, default=0.5)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--same-size", type=Path, metavar="DIR",
                    help="peers installed in DIR by install.sh: each peer's own scene against "
                         "ecsph's at the same particle and neighbour count")
    ap.add_argument("--ecsph-lists", choices=["full", "half-skin", "both"], default="both",
                    help="ecsph's pair storage in --same-size runs (see above)")
    ap.add_argument("--taylor-green-points", type=Path, metavar="FILE",
                    help="run PySPH's Taylor-Green (edac nx 25, 50, 100; tvf nx 50; 1 thread) "
                         "and write the CSV that speed_accuracy --pysph reads")
    args = ap.parse_args()
    if args.taylor_green_points is not None:
        taylor_green_points(args.taylor_green_points, args.t_end)
        return
    if args.same_size is not None:
        lists = list(LISTS) if args.ecsph_lists == "both" else [args.ecsph_lists]
        same_size(args.same_size.resolve(), lists)
        return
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
