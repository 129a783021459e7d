"""Reads an ecsph run directory with real dataframe clients and prints a summary.

    python examples/analysis.py out/taylor_green

polars scans both tables as datasets, DuckDB queries the same files with SQL, and pyarrow
reads the run metadata from a file footer. The script fails (non-zero exit) if any reader
disagrees with another or with the physics the run must show.
"""

import math
import re
import sys
from pathlib import Path

import duckdb
import polars as pl
import pyarrow.parquet as pq


def main(run: Path) -> None:
    particles = run / "particles"
    diagnostics = run / "diagnostics"

    # polars: both tables as lazy datasets.
    diag = pl.scan_parquet(diagnostics).sort("step").collect()
    snaps = (
        pl.scan_parquet(particles)
        .group_by("step")
        .agg(
            pl.col("time").first(),
            pl.len().alias("particles"),
            (0.5 * pl.col("m") * (pl.col("vx") ** 2 + pl.col("vy") ** 2)).sum().alias("kinetic"),
            pl.col("rho").min().alias("rho_min"),
            pl.col("rho").max().alias("rho_max"),
        )
        .sort("step")
        .collect()
    )
    print("snapshots (polars):")
    print(snaps)

    # DuckDB: the same numbers in SQL.
    con = duckdb.connect()
    sql = con.sql(
        f"""
        SELECT step, count(*) AS particles, sum(0.5 * m * (vx * vx + vy * vy)) AS kinetic
        FROM read_parquet('{particles}/*.parquet')
        GROUP BY step ORDER BY step
        """
    ).pl()
    diag_sql = con.sql(f"SELECT count(*) AS rows, max(step) AS last FROM read_parquet('{diagnostics}/*.parquet')").fetchall()[0]
    print(f"diagnostics (DuckDB): {diag_sql[0]} rows up to step {diag_sql[1]}")

    # Metadata from a footer.
    first = sorted(particles.glob("*.parquet"))[0]
    meta = {k.decode(): v.decode() for k, v in pq.read_metadata(first).metadata.items() if k.startswith(b"ecsph.")}
    print("run metadata:")
    for key in sorted(meta):
        print(f"  {key} = {meta[key]}")

    # Consistency checks between readers and tables.
    assert snaps["particles"].n_unique() == 1, "particle count changed between snapshots"
    assert sql["particles"].to_list() == snaps["particles"].to_list(), "DuckDB and polars disagree on row counts"
    for a, b in zip(sql["kinetic"].to_list(), snaps["kinetic"].to_list()):
        assert math.isclose(a, b, rel_tol=1e-12), (a, b)
    assert diag_sql[0] == diag.height, "DuckDB and polars disagree on the diagnostics rows"
    assert diag["step"].to_list() == list(range(diag.height)), "diagnostics steps are not contiguous"
    on_snap = diag.join(snaps.select("step", pl.col("kinetic").alias("k_particles")), on="step")
    for a, b in zip(on_snap["kinetic"].to_list(), on_snap["k_particles"].to_list()):
        assert math.isclose(a, b, rel_tol=1e-9), f"diagnostics kinetic {a} vs particle table {b}"
    assert meta["ecsph.dimension"] in ("2d", "3d")

    # Energy decay: fitted rate of the kinetic energy, and the analytic one for Taylor-Green.
    t = diag["time"].to_list()
    k = diag["kinetic"].to_list()
    pts = [(ti, math.log(ki)) for ti, ki in zip(t, k) if ti > 0]
    tm = sum(p[0] for p in pts) / len(pts)
    lm = sum(p[1] for p in pts) / len(pts)
    slope = sum((p[0] - tm) * (p[1] - lm) for p in pts) / sum((p[0] - tm) ** 2 for p in pts)
    print(f"kinetic energy: {k[0]:.6e} -> {k[-1]:.6e} J/m over t = {t[-1]:.4f} s; fitted d ln E_k / dt = {slope:.4f} 1/s")
    assert k[-1] < k[0], "kinetic energy must decay in a viscous run"

    # Units travel with the fields.
    units = {f.name: (f.metadata or {}).get(b"unit", b"").decode() for f in pq.read_schema(sorted(diagnostics.glob("*.parquet"))[0])}
    assert units["kinetic"] == "J" and units["time"] == "s", units

    # The physics the main scene must show, checked against its own metadata.
    if meta.get("ecsph.scene") == "taylor_green":
        rho0 = float(re.search(r"rho0=([0-9.eE+-]+)", meta["ecsph.eos"]).group(1))
        nu = float(meta["ecsph.mu"]) / rho0
        analytic = -16 * math.pi ** 2 * nu
        error = slope / analytic - 1
        print(f"analytic Taylor-Green rate -16 pi^2 nu = {analytic:.4f} 1/s; fitted rate off by {100 * error:+.2f}%")
        # The packed start at nx 24 decays within ~2% of the analytic rate (VALIDATION.md);
        # a broken lattice or a wrong viscosity is off by tens of percent.
        assert abs(error) < 0.05, f"fitted decay rate {slope:.4f} is {100 * error:+.1f}% off the analytic {analytic:.4f}"
        # Heat returned: internal energy is relative to the reference state, so the total is
        # readable at the kinetic energy's scale. The balance is the total less the work of
        # the walls and of every plugin's work term (the `work_*` columns: the shifting's).
        work_columns = ["wall_work"] + [c for c in diag.columns if c.startswith("work_")]
        balance = (diag["total"] - sum(diag[c] for c in work_columns)).to_list()
        drift = max(abs(e - balance[0]) for e in balance) / k[0]
        print(f"total energy less the work terms ({', '.join(work_columns)}) constant to {drift:.2e} E_k(0) (internal energy gained {(diag['internal'][-1] - diag['internal'][0]) / k[0]:+.4f} E_k(0))")
        limit = 1e-4 if meta.get("ecsph.energy_invariant", "").startswith("yes") else 1e-2
        assert drift < limit, f"total energy drifted by {drift:.2e} E_k(0) (limit {limit})"
    print(f"OK: {snaps.height} snapshots x {snaps['particles'][0]} particles, {diag.height} diagnostics rows")


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "out/taylor_green"))
