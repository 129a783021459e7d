//! Write throughput of one particle snapshot, per Parquet codec, and with the VTK copy.
//!
//! ```text
//! cargo run --release --features studies --example output_bench -- --n 1000
//! ```
//! Writes an `n x n` 2D snapshot (all registered columns) with zstd-1, snappy and no
//! compression, then zstd-1 Parquet plus the VTK file (zlib and raw), `--repeat` times each,
//! and reports rows/s and bytes/row (of the VTK file, for the VTK cases) of the best run.

use bevy_ecs::system::RunSystemOnce;
use clap::Parser;
use ecsph::output::ParquetOutput;
use ecsph::prelude::*;
use ecsph::systems::core::register_particle_columns;
use ecsph::testing::{LatticeWorld, SplitMix64};
use std::time::Instant;

#[derive(Parser, Debug)]
struct Args {
    /// Particles per side (N = n^2).
    #[arg(long, default_value_t = 1000)]
    n: usize,
    /// Repetitions per codec (the fastest is reported).
    #[arg(long, default_value_t = 3)]
    repeat: usize,
    /// Scratch directory.
    #[arg(long, default_value = "out/output_bench")]
    out: std::path::PathBuf,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let dx = 1.0 / args.n as f64;
    let mut world = LatticeWorld::<D2>::new([args.n, args.n], dx, 1.3)
        .perturbed(0.1, 1)
        .build();
    // Realistic, incompressible-looking values: random velocities, densities near rho0.
    let mut rng = SplitMix64::new(2);
    for (mut u, mut rho, mut p) in world
        .query::<(&mut Velocity<D2>, &mut Density, &mut Pressure)>()
        .iter_mut(&mut world)
    {
        u.0 = rng.vector::<DVec2>();
        rho.0 = 1000.0 * (1.0 + 0.01 * rng.uniform());
        p.0 = 100.0 * (rho.0 - 1000.0);
    }
    world
        .run_system_once(find_neighbours::<D2>)
        .map_err(|e| e.to_string())?;
    let mut cols = ParticleColumns::default();
    register_particle_columns::<D2>(&mut cols);
    world.insert_resource(cols);
    let rows = args.n * args.n;
    println!(
        "# one snapshot of {rows} rows, {} columns",
        3 + world.resource::<ParticleColumns>().names().len()
    );
    println!(
        "{:>16} {:>12} {:>12} {:>12}",
        "codec", "seconds", "rows/s", "bytes/row"
    );
    // The share of gathering the columns from the ECS (before any encoding).
    let ids = world.resource::<NeighbourList<D2>>().ids.clone();
    let mut cols = world
        .remove_resource::<ParticleColumns>()
        .expect("registered");
    let mut gather = f64::INFINITY;
    let mut arrays = Vec::new();
    for _ in 0..args.repeat {
        let start = Instant::now();
        arrays = cols.extract(&mut world, &ids);
        gather = gather.min(start.elapsed().as_secs_f64());
    }
    world.insert_resource(cols);
    println!(
        "# gathering {} columns from the World: {gather:.3} s",
        arrays.len()
    );
    let mut results = Vec::new();
    for (name, codec, vtk) in [
        ("zstd1", Codec::Zstd(1), None),
        ("snappy", Codec::Snappy, None),
        ("none", Codec::None, None),
        ("zstd1+vtk_zlib", Codec::Zstd(1), Some(VtkFormat::Zlib)),
        ("zstd1+vtk_raw", Codec::Zstd(1), Some(VtkFormat::Raw)),
    ] {
        let dir = args.out.join(name);
        let mut best = f64::INFINITY;
        let mut bytes = 0;
        for rep in 0..args.repeat {
            let mut config = OutputConfig::new(&dir)
                .codec(codec)
                .on_existing(OnExisting::Overwrite);
            config.vtk = vtk;
            let mut out = ParquetOutput::open(config)?;
            world.resource_mut::<Clock>().step = rep as u64;
            let start = Instant::now();
            let path = out.write_snapshot::<D2>(&mut world)?;
            best = best.min(start.elapsed().as_secs_f64());
            bytes = match vtk {
                Some(_) => std::fs::metadata(out.files.last().expect("written"))?.len(),
                None => std::fs::metadata(&path)?.len(),
            };
        }
        let (rate, per_row) = (rows as f64 / best, bytes as f64 / rows as f64);
        println!("{name:>16} {best:>12.3} {rate:>12.3e} {per_row:>12.1}");
        results.push((name, rate, per_row));
    }
    for (name, rate, per_row) in results {
        println!(
            "RESULT case=output_bench codec={name} rows={rows} rows_per_s={rate:.3e} bytes_per_row={per_row:.1} gather_s={gather:.3}"
        );
    }
    Ok(())
}
