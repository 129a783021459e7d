//! 2D Taylor-Green vortex in the periodic unit box, the main scene.
//!
//! `u = -U e^{bt} cos(2 pi x) sin(2 pi y)`, `v = U e^{bt} sin(2 pi x) cos(2 pi y)`,
//! `b = -8 pi^2 / Re`; the kinetic energy decays as `e^{2bt} = exp(-16 pi^2 t / Re)`.
//! Weakly-compressible start: the masses are set so that summation density reproduces the
//! exact pressure `p = -(U^2/4)(cos 4 pi x + cos 4 pi y)` through the EOS, which avoids the
//! acoustic transient of a start at uniform density.
//!
//! Writes `particles/` and `diagnostics/` Parquet tables and `kinetic_energy.png` (kinetic
//! energy against the analytic decay) into `--out` (default `out/taylor_green`).
//!
//! ```text
//! cargo run --release --example taylor_green -- --nx 50 --t-end 0.5
//! ```

mod common;

use clap::Parser;
use ecsph::output::table_files;
use ecsph::prelude::*;
use ecsph::systems::shifting::ParticleShifting;
use ecsph::validation::taylor_green::{TaylorGreen, log_slope};
use indicatif::{ProgressBar, ProgressStyle};
use std::f64::consts::PI;
use std::time::Instant;

#[derive(Parser, Debug)]
#[command(about = "2D Taylor-Green vortex (Re = 100 by default) with the MCG viscous term")]
struct Args {
    /// Particles per side.
    #[arg(long, default_value_t = 50)]
    nx: usize,
    /// End time (s).
    #[arg(long, default_value_t = 0.5)]
    t_end: f64,
    /// Reynolds number U L / nu.
    #[arg(long, default_value_t = 100.0)]
    re: f64,
    /// Sound speed c0 (m/s); U = 1 m/s.
    #[arg(long, default_value_t = 10.0)]
    c0: f64,
    /// Smoothing length over particle spacing.
    #[arg(long, default_value_t = 2.0)]
    h_over_dx: f64,
    /// Kernel: wendland_c2, cubic_spline, quintic_spline, gaussian.
    #[arg(long, default_value = "wendland_c2")]
    kernel: String,
    /// Dissipation model: mcg, morris.
    #[arg(long, default_value = "mcg")]
    model: String,
    /// Background pressure p_b (Pa).
    #[arg(long, default_value_t = 0.0)]
    background_pressure: f64,
    /// Particle shifting coefficient A (D = A h |u|max dt); 0 turns shifting off.
    #[arg(long, default_value_t = 0.0)]
    shifting: f64,
    /// Check every particle after every set (StabilityChecks::debug_invariants).
    #[arg(long)]
    debug_invariants: bool,
    /// Number of rows of the printed table.
    #[arg(long, default_value_t = 10)]
    rows: usize,
    /// Rayon threads (0: rayon's default).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Output directory (Parquet tables and the chart).
    #[arg(long, default_value = "out/taylor_green")]
    out: std::path::PathBuf,
    /// Refuse to replace the tables of an earlier run in `--out` (by default this example
    /// replaces its own output, and says so).
    #[arg(long)]
    keep: bool,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    common::set_threads(args.threads)?;
    let kernel =
        KernelKind::from_name(&args.kernel).ok_or(format!("unknown kernel `{}`", args.kernel))?;
    let model = match args.model.as_str() {
        "mcg" => PaperDissipation::MonaghanClearyGingold,
        "morris" => PaperDissipation::Morris,
        other => return Err(format!("unknown model `{other}` (mcg, morris)").into()),
    };
    if args.nx < 4 || !(args.t_end > 0.0) || !(args.re > 0.0) {
        return Err("need --nx >= 4, --t-end > 0 and --re > 0".into());
    }
    let scene = TaylorGreen {
        nx: args.nx,
        re: args.re,
        c0: args.c0,
        h_over_dx: args.h_over_dx,
        kernel,
        model,
        background_pressure: args.background_pressure,
        checks: StabilityChecks {
            debug_invariants: args.debug_invariants,
            ..Default::default()
        },
        shifting: (args.shifting > 0.0).then(|| ParticleShifting {
            coefficient: args.shifting,
            ..Default::default()
        }),
    };
    let b = scene.decay_rate();
    let replacing = !table_files(&args.out, "particles")?.is_empty()
        || !table_files(&args.out, "diagnostics")?.is_empty();
    let policy = if args.keep {
        OnExisting::Error
    } else {
        OnExisting::Overwrite
    };
    if replacing && !args.keep {
        eprintln!(
            "replacing the earlier run's tables in {}",
            args.out.display()
        );
    }
    let output = OutputConfig::new(&args.out)
        .every_time(args.t_end / args.rows as f64)
        .on_existing(policy);
    let mut sim = scene.build(Some(output))?;
    let n = sim.particle_count();
    let k0 = sim.diagnostics().kinetic;

    println!(
        "# Taylor-Green 2D: nx = {}, N = {n}, Re = {}, c0 = {}, h/dx = {}, kernel = {kernel}, model = {}",
        args.nx,
        args.re,
        args.c0,
        args.h_over_dx,
        model.name()
    );
    println!(
        "{:>10} {:>8} {:>14} {:>14} {:>10} {:>12}",
        "t", "steps", "E_k/E_k0", "exp(2bt)", "rel_err", "max|u|"
    );
    let mut times = Vec::new();
    let mut log_umax = Vec::new();
    let mut chart = vec![(0.0, 1.0)];
    // A progress bar on stderr; indicatif hides it when stderr is not a terminal.
    let progress = ProgressBar::new(1000).with_style(ProgressStyle::with_template(
        "{bar:40} t = {msg} [{elapsed} / ~{duration}]",
    )?);
    let started = Instant::now();
    for row in 1..=args.rows {
        let t = args.t_end * row as f64 / args.rows as f64;
        while sim.clock().time < t * (1.0 - 1e-12) {
            sim.step()?;
            let now = sim.clock().time;
            progress.set_position((1000.0 * now / args.t_end) as u64);
            progress.set_message(format!("{now:.4}"));
        }
        let d = sim.diagnostics();
        let exact = (2.0 * b * d.time).exp();
        println!(
            "{:>10.4} {:>8} {:>14.6e} {:>14.6e} {:>10.2e} {:>12.6e}",
            d.time,
            d.step,
            d.kinetic / k0,
            exact,
            d.kinetic / k0 / exact - 1.0,
            d.max_speed
        );
        times.push(d.time);
        log_umax.push(d.max_speed.ln());
        chart.push((d.time, d.kinetic / k0));
    }
    progress.finish_and_clear();
    let wall = started.elapsed().as_secs_f64();
    let files = sim.finish()?;
    let steps = sim.clock().step;

    let l1 = scene.l1_error(&mut sim);
    let slope = log_slope(
        &times
            .iter()
            .zip(&log_umax)
            .map(|(t, l)| (*t, l.exp()))
            .collect::<Vec<_>>(),
    );
    let rate = (n as f64 * steps as f64) / wall;
    let png = args.out.join("kinetic_energy.png");
    plot(&png, &chart, b, args.t_end, args.nx)?;
    println!(
        "# wrote {} Parquet files and {} under {}",
        files.len(),
        png.display(),
        args.out.display()
    );
    println!(
        "# wall {wall:.2} s, {steps} steps, {rate:.3e} particle-steps/s, {} threads",
        rayon::current_num_threads()
    );
    println!(
        "RESULT case=taylor_green nx={} t_end={} l1={l1:.4} decay_fit={slope:.4} decay_exact={b:.4} particle_steps_per_s={rate:.3e}",
        args.nx, args.t_end
    );
    Ok(())
}

/// Kinetic energy against the analytic decay, as a PNG (pure-Rust rendering, embedded font).
fn plot(
    path: &std::path::Path,
    points: &[(f64, f64)],
    b: f64,
    t_end: f64,
    nx: usize,
) -> Result<(), Box<dyn std::error::Error>> {
    use plotters::prelude::*;
    common::register_font()?;
    let root = BitMapBackend::new(path, (800, 560)).into_drawing_area();
    root.fill(&WHITE)?;
    let y_min = points
        .iter()
        .map(|p| p.1)
        .fold((2.0 * b * t_end).exp(), f64::min)
        * 0.95;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!(
                "Taylor-Green vortex, Re = {:.0}, nx = {nx}",
                -8.0 * PI * PI / b
            ),
            ("sans-serif", 24),
        )
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(64)
        .build_cartesian_2d(0.0..t_end, y_min..1.02)?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_desc("E_k / E_k(0)")
        .label_style(("sans-serif", 16))
        .draw()?;
    let exact: Vec<(f64, f64)> = (0..=200)
        .map(|k| {
            let t = t_end * k as f64 / 200.0;
            (t, (2.0 * b * t).exp())
        })
        .collect();
    chart
        .draw_series(LineSeries::new(exact, BLACK.stroke_width(2)))?
        .label("exact exp(2bt)")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
    chart
        .draw_series(points.iter().map(|&p| Circle::new(p, 5, RED.filled())))?
        .label("ecsph (MCG)")
        .legend(|(x, y)| Circle::new((x + 10, y), 5, RED.filled()));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 16))
        .draw()?;
    root.present()?;
    Ok(())
}
