#!/usr/bin/env bash
# The scaling table of BENCHMARKS.md ("Distributed runs"): ranks x rayon threads on the 2D and
# 3D Taylor-Green vortex, each configuration a separate `mpirun`, the configurations
# alternated `REPS` times so that a shared host's drift hits them alike; then the ghost
# fractions on 8 oversubscribed ranks and the peak memory per rank. Prints the example's
# `RESULT` lines.
#
#   cargo build --release --features mpi,studies --example distributed
#   examples/distributed_scaling.sh [REPS]     (BENCHMARKS.md's table: REPS = 6)
set -euo pipefail
cd "$(dirname "$0")/.."
reps="${1:-3}"
bin=target/release/examples/distributed
run() { mpirun -n "$1" "$bin" --threads "$2" "${@:3}" | grep '^RESULT'; }
# Each repetition runs the three configurations in the order after the last one's (1 x 1
# first, then 2 x 1 first, then 1 x 2 first), so that no configuration always runs first.
orders=("1 1,2 1,1 2" "2 1,1 2,1 1" "1 2,1 1,2 1")
for rep in $(seq "$reps"); do
    IFS=, read -ra cfgs <<< "${orders[$(( (rep - 1) % 3 ))]}"
    for cfg in "${cfgs[@]}"; do
        set -- $cfg
        run "$1" "$2" --scene taylor-green3d --n 64 --relax 20 --steps 30
        run "$1" "$2" --scene taylor-green --n 1000 --relax 20 --steps 30
    done
done
# Ghosts per owned particle on 8 ranks (oversubscribed: the rates mean nothing here).
run 8 1 --scene taylor-green3d --n 64 --relax 20 --steps 2
run 8 1 --scene taylor-green3d --n 64 --relax 20 --steps 2 --partition slabs
# Peak resident memory per rank, 3D 96^3 built per rank (the lattice without packing: the
# packing runs on the whole lattice), 1, 2, 4 and 8 ranks, with freed blocks returned to the
# system and under glibc's default heap policy; then the speed each costs on 2 ranks at 64^3.
for ranks in 1 2 4 8; do
    run "$ranks" 1 --scene taylor-green3d --n 96 --relax 0 --steps 3 --return-freed-memory
    run "$ranks" 1 --scene taylor-green3d --n 96 --relax 0 --steps 3
done
for rep in $(seq "$reps"); do
    run 2 1 --scene taylor-green3d --n 64 --relax 20 --steps 30 --return-freed-memory
    run 2 1 --scene taylor-green3d --n 64 --relax 20 --steps 30
done
# The weak-scaling model's measured inputs: ghosts, bytes and collectives per rank and step on
# 8 and 27 oversubscribed ranks.
run 8 1 --scene taylor-green3d --n 48 --relax 20 --steps 3
run 27 1 --scene taylor-green3d --n 48 --relax 20 --steps 3
