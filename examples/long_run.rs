//! Resident memory over a long run: a small periodic scene stepped `--steps` times (1e6 by
//! default), the process's resident set size sampled every tenth of the run. The
//! diagnostics log keeps a bounded window of rows (`DiagnosticsLog`), and a run with output
//! writes every row to Parquet before it is dropped, so memory stays flat however long the run.
//!
//! ```text
//! cargo run --release --features studies --example long_run                       # 1e6 steps, no output
//! cargo run --release --features studies --example long_run -- --output --steps 200000
//! ```
//! Reads `VmRSS` from `/proc/self/status` (Linux).

mod common;

use clap::Parser;
use ecsph::prelude::*;

#[derive(Parser, Debug)]
struct Args {
    /// Steps to run.
    #[arg(long, default_value_t = 1_000_000)]
    steps: u64,
    /// Particles per side of the periodic box.
    #[arg(long, default_value_t = 8)]
    nx: usize,
    /// Also write Parquet (a snapshot every `steps / 10` steps, diagnostics every step).
    #[arg(long)]
    output: bool,
    /// Output directory (with `--output`).
    #[arg(long, default_value = "out/long_run")]
    out: std::path::PathBuf,
}

/// Resident set size (bytes), from `/proc/self/status`.
fn rss() -> u64 {
    common::proc_status_bytes("VmRSS:").unwrap_or(0)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let dx = 1.0 / args.nx as f64;
    let mut b = Simulation::<D2>::builder()
        .name("long_run")
        .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
        .kernel(KernelKind::WendlandC2, 2.0 * dx)
        .scheme(Colagrossi2017::new(
            WeaklyCompressible::linear(1.0, 10.0),
            1e-3,
        ));
    if args.output {
        b = b.output(
            OutputConfig::new(&args.out)
                .every_steps((args.steps / 10).max(1))
                .on_existing(OnExisting::Overwrite),
        );
    }
    let mut sim = b.build()?;
    let pts = ecsph::scene::lattice::<D2>([args.nx, args.nx, 1], dx);
    sim.spawn_fluid(&pts, dx, |r| {
        let (x, y) = (
            2.0 * std::f64::consts::PI * r.x,
            2.0 * std::f64::consts::PI * r.y,
        );
        DVec2::new(-x.cos() * y.sin(), x.sin() * y.cos()) * 0.1
    });
    sim.initialize()?;
    let start = std::time::Instant::now();
    let mut samples = vec![(0u64, rss())];
    let chunk = (args.steps / 10).max(1);
    let mut done = 0;
    while done < args.steps {
        let n = chunk.min(args.steps - done);
        sim.run_steps(n)?;
        done += n;
        samples.push((done, rss()));
        println!(
            "step {done:>9}: rss {:.1} MB, log rows {}",
            samples.last().unwrap().1 as f64 / 1e6,
            sim.diagnostics_log().len()
        );
    }
    sim.finish()?;
    let wall = start.elapsed().as_secs_f64();
    // Growth after the first tenth (allocators and the log's first window settle there).
    let first = samples[1].1 as f64;
    let last = samples.last().unwrap().1 as f64;
    let peak = samples.iter().map(|s| s.1).max().unwrap() as f64;
    println!(
        "RESULT case=long_run steps={} particles={} output={} rss_start_mb={:.2} rss_after_first_tenth_mb={:.2} rss_end_mb={:.2} rss_peak_mb={:.2} growth_after_first_tenth_mb={:.3} wall_s={wall:.1}",
        args.steps,
        args.nx * args.nx,
        args.output,
        samples[0].1 as f64 / 1e6,
        first / 1e6,
        last / 1e6,
        peak / 1e6,
        (last - first) / 1e6,
    );
    Ok(())
}
