//! Monaghan's (1994) elliptical drop: an inviscid disc with a free surface stretching into
//! an ellipse, against the analytic semi-axes, for each density treatment of a free surface
//! (see `ecsph::validation::elliptical_drop`): plain summation, summation with calibrated
//! masses, and the continuity form with and without density diffusion.
//!
//! Writes per method the semi-axis history (`axes.parquet`), the particle tables of the
//! continuity run and `axes.png` into `--out` (default `out/elliptical_drop`).
//!
//! ```text
//! cargo run --release --features studies --example elliptical_drop -- --n-radius 20
//! ```

mod common;

use clap::Parser;
use common::{Column, Series, chart, write_table};
use ecsph::prelude::*;
use ecsph::validation::elliptical_drop::{DropDensity, EllipticalDrop, exact_axes};
use std::time::Instant;

#[derive(Parser, Debug)]
struct Args {
    /// Particles per radius.
    #[arg(long, default_value_t = 20)]
    n_radius: usize,
    /// Smoothing length over particle spacing.
    #[arg(long, default_value_t = 1.3)]
    h_over_dx: f64,
    /// End time (s).
    #[arg(long, default_value_t = 0.0076)]
    t_end: f64,
    /// Sound speed (m/s).
    #[arg(long, default_value_t = 1400.0)]
    c0: f64,
    /// Output samples per run.
    #[arg(long, default_value_t = 8)]
    rows: usize,
    /// Output directory.
    #[arg(long, default_value = "out/elliptical_drop")]
    out: std::path::PathBuf,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    common::init_logging();
    let args = Args::parse();
    if args.n_radius < 4 || !(args.t_end > 0.0) || args.rows == 0 {
        return Err("need --n-radius >= 4, --t-end > 0, --rows >= 1".into());
    }
    let methods = [
        DropDensity::Summation,
        DropDensity::CalibratedSummation,
        DropDensity::Continuity(0.0),
        DropDensity::Continuity(0.1),
    ];
    println!(
        "# elliptical drop: R = 1 m, A0 = 100 1/s, c0 = {} m/s, {} particles per radius, h/dx = {}",
        args.c0, args.n_radius, args.h_over_dx
    );
    println!(
        "{:>24} {:>10} {:>10} {:>10} {:>12} {:>12}",
        "method", "t", "b/R", "exact", "b_err", "energy_err"
    );
    let (mut col_m, mut col_t, mut col_a, mut col_b, mut col_ea, mut col_eb) =
        (vec![], vec![], vec![], vec![], vec![], vec![]);
    let mut series = Vec::new();
    let mut results = Vec::new();
    for (k, &density) in methods.iter().enumerate() {
        let scene = EllipticalDrop {
            n_radius: args.n_radius,
            h_over_dx: args.h_over_dx,
            c0: args.c0,
            density,
            ..Default::default()
        };
        let output = (density == DropDensity::Continuity(0.1)).then(|| {
            OutputConfig::new(&args.out)
                .every_time(args.t_end / args.rows as f64)
                .on_existing(OnExisting::Overwrite)
        });
        let name = density.name();
        let mut sim = match scene.build(output) {
            Ok(s) => s,
            Err(e) => {
                println!("{name:>24} failed to start: {e}");
                continue;
            }
        };
        let (mx0, my0) = EllipticalDrop::moments(&mut sim);
        let e0 = sim.diagnostics().total;
        let ek0 = sim.diagnostics().kinetic;
        let started = Instant::now();
        let (mut worst, mut energy, mut failed) = (0.0f64, 0.0, None);
        let mut points = vec![(0.0, 1.0)];
        for row in 1..=args.rows {
            let t = args.t_end * row as f64 / args.rows as f64;
            if let Err(e) = sim.run_until(t) {
                failed = Some(e.to_string());
                break;
            }
            let (mx, my) = EllipticalDrop::moments(&mut sim);
            let (a, _) = exact_axes(scene.a0, t);
            let (bx, by) = (mx / mx0, my / my0);
            let err = (by * a - 1.0).abs();
            worst = worst.max(err);
            energy = (sim.diagnostics().total - e0) / ek0;
            println!(
                "{name:>24} {t:>10.5} {by:>10.4} {:>10.4} {err:>12.3e} {energy:>12.3e}",
                1.0 / a
            );
            col_m.push(name.clone());
            col_t.push(t);
            col_a.push(bx);
            col_b.push(by);
            col_ea.push(a);
            col_eb.push(1.0 / a);
            points.push((t, by));
        }
        let wall = started.elapsed().as_secs_f64();
        sim.finish()?;
        if let Some(e) = &failed {
            println!("{name:>24} stopped: {e}");
        }
        series.push(Series::points(name.clone(), points, k + 1));
        results.push((
            name,
            worst,
            energy,
            wall,
            sim.clock().step,
            failed.is_some(),
        ));
    }
    let exact: Vec<(f64, f64)> = (0..=100)
        .map(|i| {
            let t = args.t_end * i as f64 / 100.0;
            (t, 1.0 / exact_axes(100.0, t).0)
        })
        .collect();
    series.insert(0, Series::line("analytic", exact, 0));
    write_table(
        &args.out.join("axes.parquet"),
        vec![
            Column::Str("method", col_m),
            Column::F64("t", col_t),
            Column::F64("a_over_a0", col_a),
            Column::F64("b_over_b0", col_b),
            Column::F64("exact_a", col_ea),
            Column::F64("exact_b", col_eb),
        ],
    )?;
    let png = args.out.join("axes.png");
    chart(
        &png,
        &format!("elliptical drop, {} particles per radius", args.n_radius),
        "t (s)",
        "semi-major axis / R",
        &series,
    )?;
    println!(
        "# wrote {} and axes.parquet under {}",
        png.display(),
        args.out.display()
    );
    for (name, worst, energy, wall, steps, failed) in results {
        println!(
            "RESULT case=elliptical_drop method={name} n_radius={} t_end={} steps={steps} semi_axis_err={worst:.4e} energy_err={energy:.3e} stopped={failed} wall_s={wall:.2}",
            args.n_radius, args.t_end
        );
    }
    Ok(())
}
