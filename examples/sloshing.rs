//! Sloshing in a tank shaken horizontally (`ecsph::validation::sloshing`): the first mode's
//! amplitude and the elevation at the left wall against the linear theory at small
//! amplitude, at several resolutions; and a long run at large amplitude near resonance,
//! counting the particles put back from the walls (impacts on the lid) and checking that none
//! is lost.
//!
//! Writes `linear.parquet` (every sample of every resolution), `linear.png` and, with
//! `--long`, `long.parquet` into `--out` (default `out/sloshing`).
//!
//! ```text
//! cargo run --release --features studies --example sloshing                       # n = 20, 40, 80 to t = 4 s
//! cargo run --release --features studies --example sloshing -- --n 20 --long 30   # and 30 s at A = 2 cm, omega = omega_1
//! ```

mod common;

use clap::Parser;
use common::{Column, Series, write_table};
use ecsph::prelude::*;
use ecsph::validation::sloshing::{SloshSample, SloshingTank, errors};
use std::time::Instant;

#[derive(Parser, Debug)]
struct Args {
    /// Particles across the tank width (comma-separated list).
    #[arg(long, value_delimiter = ',', default_value = "20,40,80")]
    n: Vec<usize>,
    /// Simulated time of the small-amplitude runs (s).
    #[arg(long, default_value_t = 4.0)]
    t_end: f64,
    /// Excitation amplitude of the small-amplitude runs (m).
    #[arg(long, default_value_t = 0.002)]
    amplitude: f64,
    /// Excitation frequency over the first mode's.
    #[arg(long, default_value_t = 0.9)]
    frequency_ratio: f64,
    /// Sound speed over sqrt(g h).
    #[arg(long, default_value_t = 10.0)]
    mach_factor: f64,
    /// Artificial-viscosity coefficient alpha.
    #[arg(long, default_value_t = 0.01)]
    alpha: f64,
    /// Density-diffusion coefficient delta (Antuono et al. 2010).
    #[arg(long, default_value_t = 0.1)]
    delta: f64,
    /// Simulated time of the large-amplitude run at the first n (s; 0: none).
    #[arg(long, default_value_t = 0.0)]
    long: f64,
    /// Amplitude of the large-amplitude run (m).
    #[arg(long, default_value_t = 0.02)]
    long_amplitude: f64,
    /// Rayon threads (0: rayon's default).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Output directory.
    #[arg(long, default_value = "out/sloshing")]
    out: std::path::PathBuf,
}

fn main() -> std::process::ExitCode {
    common::main(|args: &Args| args.threads, run)
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    if args.n.iter().any(|&n| n < 8) || !(args.t_end > 0.0) {
        return Err("need every --n >= 8 and --t-end > 0".into());
    }
    std::fs::create_dir_all(&args.out)?;
    let mut rows: Vec<(usize, SloshSample)> = Vec::new();
    let mut series = Vec::new();
    let mut results = Vec::new();
    for (k, &n) in args.n.iter().enumerate() {
        let scene = SloshingTank {
            n,
            amplitude: args.amplitude,
            frequency_ratio: args.frequency_ratio,
            mach_factor: args.mach_factor,
            alpha: args.alpha,
            delta: args.delta,
            ..Default::default()
        };
        let mut sim = scene.build(None)?;
        println!(
            "# sloshing, n = {n} across: {} particles, omega_1 = {:.4} rad/s, omega = {:.4}, A = {} m, nu = {:.3e} m^2/s, c0 = {:.2} m/s",
            sim.particle_count(),
            scene.omega_n(1),
            scene.omega(),
            scene.amplitude,
            scene.nu(),
            scene.c0()
        );
        let started = Instant::now();
        let samples = scene.run(&mut sim, args.t_end, 0.02)?;
        let wall_s = started.elapsed().as_secs_f64();
        println!(
            "{:>7} {:>12} {:>12} {:>12} {:>12}",
            "t", "beta_1", "theory", "eta_wall", "theory"
        );
        for s in samples.iter().step_by(10) {
            println!(
                "{:>7.3} {:>12.4e} {:>12.4e} {:>12.4e} {:>12.4e}",
                s.time, s.beta, s.beta_theory, s.wall, s.wall_theory
            );
        }
        let (e_beta, e_wall) = errors(&samples);
        let pen = sim
            .world()
            .resource::<WallPenetrationCount>()
            .total_corrected;
        results.push(format!(
            "RESULT case=sloshing_linear n={n} amplitude={} frequency_ratio={} mach_factor={} alpha={} delta={} t_end={} beta1_err={e_beta:.4e} wall_err={e_wall:.4e} wall_corrections={pen} particles={} steps={} wall_s={wall_s:.1}",
            scene.amplitude,
            scene.frequency_ratio,
            scene.mach_factor,
            scene.alpha,
            scene.delta,
            args.t_end,
            sim.particle_count(),
            sim.clock().step
        ));
        series.push(Series::line(
            format!("SPH, n = {n}"),
            samples.iter().map(|s| (s.time, s.wall)).collect(),
            k + 1,
        ));
        if k + 1 == args.n.len() {
            series.push(Series::line(
                format!("linear theory (nu of n = {n})"),
                samples.iter().map(|s| (s.time, s.wall_theory)).collect(),
                0,
            ));
        }
        rows.extend(samples.into_iter().map(|s| (n, s)));
    }
    write_table(
        &args.out.join("linear.parquet"),
        vec![
            Column::U64("n", rows.iter().map(|r| r.0 as u64).collect()),
            Column::F64("time", rows.iter().map(|r| r.1.time).collect()),
            Column::F64("beta1", rows.iter().map(|r| r.1.beta).collect()),
            Column::F64(
                "beta1_theory",
                rows.iter().map(|r| r.1.beta_theory).collect(),
            ),
            Column::F64("eta_wall", rows.iter().map(|r| r.1.wall).collect()),
            Column::F64(
                "eta_wall_theory",
                rows.iter().map(|r| r.1.wall_theory).collect(),
            ),
        ],
    )?;
    common::chart(
        &args.out.join("linear.png"),
        "Sloshing: elevation at the left wall (windowed)",
        "t (s)",
        "eta (m)",
        &series,
    )?;
    if args.long > 0.0 {
        results.push(long_run(&args)?);
    }
    for r in results {
        println!("{r}");
    }
    Ok(())
}

/// The large-amplitude run at resonance: counts of wall corrections and particles.
fn long_run(args: &Args) -> Result<String, Box<dyn std::error::Error>> {
    let n = args.n[0];
    let scene = SloshingTank {
        n,
        amplitude: args.long_amplitude,
        frequency_ratio: 1.0,
        mach_factor: args.mach_factor,
        alpha: args.alpha,
        delta: args.delta,
        ..Default::default()
    };
    let mut sim = scene.build(None)?;
    let count = sim.particle_count();
    println!(
        "# long run: n = {n}, A = {} m at omega_1, {} s",
        scene.amplitude, args.long
    );
    let started = Instant::now();
    let mut rows = Vec::new();
    let samples = (args.long / 0.5).ceil() as usize;
    let mut stopped = None;
    for s in 1..=samples {
        if let Err(e) = sim.run_until((0.5 * s as f64).min(args.long)) {
            println!("# stopped at t = {:.3} s: {e}", sim.clock().time);
            stopped = Some(sim.clock().time);
            break;
        }
        let d = sim.diagnostics().clone();
        let pen = *sim.world().resource::<WallPenetrationCount>();
        rows.push((d.time, d.kinetic, pen.total_corrected, pen.deepest_ever));
        if s % 4 == 0 {
            println!(
                "t {:>7.2}  kinetic {:>10.3e} J  put back {:>8}  deepest {:.2e} dx",
                d.time,
                d.kinetic,
                pen.total_corrected,
                pen.deepest_ever / scene.dx()
            );
        }
    }
    let wall_s = started.elapsed().as_secs_f64();
    let pen = *sim.world().resource::<WallPenetrationCount>();
    write_table(
        &args.out.join("long.parquet"),
        vec![
            Column::F64("time", rows.iter().map(|r| r.0).collect()),
            Column::F64("kinetic", rows.iter().map(|r| r.1).collect()),
            Column::U64("wall_corrections_total", rows.iter().map(|r| r.2).collect()),
            Column::F64("wall_depth_max", rows.iter().map(|r| r.3).collect()),
        ],
    )?;
    Ok(format!(
        "RESULT case=sloshing_long n={n} amplitude={} t_end={} stopped_at={} particles_start={count} particles_end={} wall_corrections={} deepest_over_dx={:.3e} steps={} wall_s={wall_s:.1}",
        scene.amplitude,
        args.long,
        stopped.map_or("none".to_string(), |t| format!("{t:.3}")),
        sim.particle_count(),
        pen.total_corrected,
        pen.deepest_ever / scene.dx(),
        sim.clock().step
    ))
}
