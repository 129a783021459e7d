//! A hydrostatic tank (2D, 1 m deep, 1 m wide, walls, gravity) that must stay at rest: the
//! spurious speed against `sqrt(g H)`, the pressure next to the bottom against
//! `rho0 g (H - y)`, and the fluid particles found inside the walls, with the density
//! diffusion of Antuono et al. (2010, renormalised gradient, the default) and of Molteni &
//! Colagrossi (2009).
//!
//! Writes `states.parquet` (every sampled time, both diffusions) and `max_speed.png` into
//! `--out` (default `out/hydrostatic`).
//!
//! ```text
//! cargo run --release --features studies --example hydrostatic                  # 50 s, 20 particles over the depth
//! cargo run --release --features studies --example hydrostatic -- --n 40 --t-end 10
//! ```

mod common;

use clap::Parser;
use common::{Column, Series, write_table};
use ecsph::validation::SceneBuild;
use ecsph::validation::hydrostatic::{Diffusion, HydrostaticTank};
use std::time::Instant;

#[derive(Parser, Debug)]
struct Args {
    /// Particles over the depth.
    #[arg(long, default_value_t = 20)]
    n: usize,
    /// Simulated time (s).
    #[arg(long, default_value_t = 50.0)]
    t_end: f64,
    /// Density diffusions to run: antuono, molteni.
    #[arg(long, value_delimiter = ',', default_value = "antuono,molteni")]
    diffusion: Vec<String>,
    /// Density-diffusion coefficient delta.
    #[arg(long, default_value_t = 0.1)]
    delta: f64,
    /// Number of sampled times.
    #[arg(long, default_value_t = 50)]
    samples: usize,
    /// Rayon threads (0: rayon's default).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Output directory.
    #[arg(long, default_value = "out/hydrostatic")]
    out: std::path::PathBuf,
}

fn main() -> std::process::ExitCode {
    common::main(|args: &Args| args.threads, run)
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    if args.n < 4 || !(args.t_end > 0.0) || args.samples == 0 {
        return Err("need --n >= 4, --t-end > 0 and --samples >= 1".into());
    }
    std::fs::create_dir_all(&args.out)?;
    let mut rows: Vec<(String, ecsph::validation::hydrostatic::TankState)> = Vec::new();
    let mut series = Vec::new();
    let mut results = Vec::new();
    for (k, name) in args.diffusion.iter().enumerate() {
        let diffusion = match name.as_str() {
            "antuono" => Diffusion::Antuono2010,
            "molteni" => Diffusion::MolteniColagrossi2009,
            other => return Err(format!("unknown diffusion `{other}` (antuono, molteni)").into()),
        };
        let scene = HydrostaticTank {
            n: args.n,
            delta: args.delta,
            diffusion,
            ..Default::default()
        };
        let mut sim = scene.build(None)?;
        println!(
            "# hydrostatic tank, {name}: H = {} m, {} particles over the depth, {} fluid particles, c0 = {:.2} m/s, delta = {}",
            scene.depth,
            args.n,
            sim.particle_count(),
            scene.c0(),
            args.delta
        );
        println!(
            "{:>8} {:>9} {:>14} {:>14} {:>14} {:>9}",
            "t", "steps", "max|u|/sqrt(gH)", "bottom p err", "bottom p bias", "in walls"
        );
        let started = Instant::now();
        let mut points = Vec::new();
        let (mut worst_speed, mut worst_p, mut worst_in): (f64, f64, usize) = (0.0, 0.0, 0);
        let mut stopped = None;
        for s in 1..=args.samples {
            // A run that fails (a particle through a wall, out of the domain) is a result:
            // reported, and the other diffusions still run.
            if let Err(e) = sim.run_until(args.t_end * s as f64 / args.samples as f64) {
                println!("# stopped at t = {:.3} s: {e}", sim.clock().time);
                stopped = Some(sim.clock().time);
                break;
            }
            let st = scene.state(&mut sim);
            println!(
                "{:>8.3} {:>9} {:>14.4e} {:>14.4e} {:>14.4e} {:>9}",
                st.time,
                sim.clock().step,
                st.max_speed,
                st.bottom_pressure_error,
                st.bottom_pressure_bias,
                st.in_walls
            );
            // The acoustic start settles within the first seconds; the state after it is
            // what "stays at rest" is about.
            if st.time >= 0.1 * args.t_end {
                worst_speed = worst_speed.max(st.max_speed);
                worst_p = worst_p.max(st.bottom_pressure_error);
            }
            worst_in = worst_in.max(st.in_walls);
            points.push((st.time, st.max_speed));
            rows.push((name.clone(), st));
        }
        let last = scene.state(&mut sim);
        let wall = started.elapsed().as_secs_f64();
        results.push(format!(
            "RESULT case=hydrostatic diffusion={name} n={} t_end={} stopped_at={} max_speed_late={worst_speed:.3e} final_speed={:.3e} bottom_p_err_late={worst_p:.3e} final_bottom_p_bias={:.3e} max_in_walls={worst_in} steps={} wall_s={wall:.1}",
            args.n,
            args.t_end,
            stopped.map_or("none".to_string(), |t| format!("{t:.3}")),
            last.max_speed,
            last.bottom_pressure_bias,
            sim.clock().step
        ));
        series.push(Series::line(
            format!("{name}: max |u| / sqrt(gH)"),
            points,
            k,
        ));
    }
    write_table(
        &args.out.join("states.parquet"),
        vec![
            Column::Str("diffusion", rows.iter().map(|r| r.0.clone()).collect()),
            Column::F64("time", rows.iter().map(|r| r.1.time).collect()),
            Column::F64(
                "max_speed_over_sqrt_gh",
                rows.iter().map(|r| r.1.max_speed).collect(),
            ),
            Column::F64(
                "bottom_pressure_error",
                rows.iter().map(|r| r.1.bottom_pressure_error).collect(),
            ),
            Column::F64(
                "bottom_pressure_bias",
                rows.iter().map(|r| r.1.bottom_pressure_bias).collect(),
            ),
            Column::U64(
                "in_walls",
                rows.iter().map(|r| r.1.in_walls as u64).collect(),
            ),
        ],
    )?;
    common::chart(
        &args.out.join("max_speed.png"),
        &format!("Hydrostatic tank, {} particles over the depth", args.n),
        "t (s)",
        "max |u| / sqrt(g H)",
        &series,
    )?;
    println!(
        "# wrote {0}/states.parquet and {0}/max_speed.png",
        args.out.display()
    );
    for r in results {
        println!("{r}");
    }
    Ok(())
}
