"""Reads the particle table of a distributed run (every rank's files) with polars and DuckDB
as one dataset, and checks that each snapshot holds every particle exactly once.

    python3 examples/distributed_check.py OUT_DIR PARTICLES
"""

import sys

import duckdb
import polars as pl

out, expected = sys.argv[1], int(sys.argv[2])
particles = f"{out}/particles/*.parquet"

df = pl.read_parquet(particles)
ranks = {p.split(".r")[-1] for p in __import__("glob").glob(particles)}
per_step = df.group_by("step").agg(pl.len().alias("rows"), pl.col("id").n_unique().alias("ids"))
assert len(ranks) >= 2, f"expected files of several ranks, got {sorted(ranks)}"
assert (per_step["rows"] == expected).all(), per_step
assert (per_step["ids"] == expected).all(), per_step

con = duckdb.connect()
rows = con.execute(
    f"select step, count(*), count(distinct id) from read_parquet('{particles}') group by step"
).fetchall()
assert all(n == expected and u == expected for _, n, u in rows), rows
diag = pl.read_parquet(f"{out}/diagnostics/*.parquet")
assert diag["step"].n_unique() == diag.height, "diagnostics written once per step"
print(f"{len(rows)} snapshots from {len(ranks)} ranks, {expected} particles each, read as one table")
