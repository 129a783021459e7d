//! 2D Taylor-Green vortex in the periodic unit box, the main scene.
//!
//! `u = -U e^{bt} cos(2 pi x) sin(2 pi y)`, `v = U e^{bt} sin(2 pi x) cos(2 pi y)`,
//! `b = -8 pi^2 / Re`; the kinetic energy decays as `e^{2bt} = exp(-16 pi^2 t / Re)`.
//! Weakly-compressible start: the masses are set so that summation density reproduces the
//! exact pressure `p = -(U^2/4)(cos 4 pi x + cos 4 pi y)` through the EOS, which avoids the
//! acoustic transient of a start at uniform density.
//!
//! By default the most accurate configuration measured: the paper's model (summation density,
//! linear EOS, MCG, the entropy equation II.12 with pairwise-split heating) started from a
//! packed particle arrangement (`ecsph::scene::relax` of a lattice perturbed by half a
//! spacing, 1000 iterations), with weak particle shifting (Lind et al. 2012, A = 0.25).
//! `--shifting 0` is the paper's model alone; `--lattice` starts on the regular lattice,
//! where the stretched lattice breaks up at t ~ 0.15 s.
//!
//! Writes `particles/` and `diagnostics/` Parquet tables and `energy.png` (kinetic energy
//! against the analytic decay, the internal energy gained, the total) into `--out` (default
//! `out/taylor_green`).
//!
//! ```text
//! cargo run --release --example taylor_green
//! cargo run --release --example taylor_green -- --shifting 0
//! cargo run --release --example taylor_green -- --lattice --shifting 0
//! ```

mod common;

use clap::Parser;
use ecsph::output::table_files;
use ecsph::prelude::*;
use ecsph::systems::shifting::{
    ConsistentShifting, ParticleShifting, ShiftingWork, TransportVelocity,
};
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
    /// Kernel: wendland_c2, cubic_spline, quintic_spline, gaussian, wendland_c4, wendland_c6.
    #[arg(long, default_value = "wendland_c2")]
    kernel: String,
    /// Dissipation model: mcg, morris.
    #[arg(long, default_value = "mcg")]
    model: String,
    /// Weight the dissipation's pairs with the fourth-moment correction (`FourthMomentCorrected`).
    #[arg(long)]
    fourth_moment: bool,
    /// The pressure force with Bonet & Lok's (1999) kernel-gradient correction (`BonetLok1999`).
    #[arg(long)]
    kernel_correction: bool,
    /// Background pressure p_b (Pa).
    #[arg(long, default_value_t = 0.0)]
    background_pressure: f64,
    /// Particle shifting coefficient A (D = A h |u|max dt); 0 turns shifting off.
    #[arg(long, default_value_t = 0.25)]
    shifting: f64,
    /// The transport-velocity formulation (Adami, Hu & Adams 2013) with background pressure
    /// p_b = F rho0 c0^2, in place of the particle shifting; 0 (the default) leaves it off.
    #[arg(long, default_value_t = 0.0)]
    transport_velocity: f64,
    /// With --transport-velocity: leave out its extra stress A = rho u (u~ - u).
    #[arg(long)]
    no_extra_stress: bool,
    /// Consistent shifting (Sun et al. 2019) with coefficient --shifting A, in place of the
    /// particle shifting: the shift as a velocity A h |u|max sum_j [..], with the convective
    /// terms of the extra motion in the momentum equation.
    #[arg(long)]
    consistent_shifting: bool,
    /// With --consistent-shifting: leave out its momentum terms (the shift velocity alone).
    #[arg(long)]
    no_ale_terms: bool,
    /// Each pair stored once (`HalfPairLoops`): the same run to round-off, faster; covers the
    /// default particle shifting, not --consistent-shifting or --transport-velocity.
    #[arg(long)]
    half_pairs: bool,
    /// A Verlet skin (`NeighbourSkin`, a fraction of the kernel support, e.g. 0.1): the
    /// neighbour list is kept while the particles move less than half the skin; the same run
    /// to round-off, fewer builds.
    #[arg(long)]
    skin: Option<f64>,
    /// Start on the regular lattice (no perturbation, no packing).
    #[arg(long)]
    lattice: bool,
    /// Carry the velocity to the shifted position (first-order Taylor correction); measured
    /// mixed: better at nx 50 / t 0.5, worse at nx 25 and at t 2 (VALIDATION.md).
    #[arg(long)]
    velocity_correction: bool,
    /// Entropy equation (II.12): pairwise_split, paper, none.
    #[arg(long, default_value = "pairwise_split")]
    entropy: String,
    /// Random displacement of the starting lattice before packing (fraction of dx).
    #[arg(long, default_value_t = 0.5)]
    perturb: f64,
    /// Packing iterations on the perturbed starting lattice.
    #[arg(long, default_value_t = 1000)]
    relax: usize,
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
    /// Each snapshot also as VTK for ParaView (`vtk/*.vtu`, opened through `particles.pvd`).
    #[arg(long)]
    vtk: bool,
}

fn main() -> std::process::ExitCode {
    common::main(|args: &Args| args.threads, run)
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    let kernel =
        KernelKind::from_name(&args.kernel).ok_or(format!("unknown kernel `{}`", args.kernel))?;
    let model = match args.model.as_str() {
        "mcg" => PaperDissipation::MonaghanClearyGingold,
        "morris" => PaperDissipation::Morris,
        other => return Err(format!("unknown model `{other}` (mcg, morris)").into()),
    };
    let entropy = match args.entropy.as_str() {
        "pairwise_split" => Some(EntropyForm::PairwiseSplit),
        "paper" => Some(EntropyForm::Paper),
        "none" => None,
        other => {
            return Err(
                format!("unknown entropy form `{other}` (pairwise_split, paper, none)").into(),
            );
        }
    };
    if args.nx < 4
        || !(args.t_end > 0.0)
        || !(args.re > 0.0)
        || !(args.shifting >= 0.0)
        || !(args.transport_velocity >= 0.0)
    {
        return Err(
            "need --nx >= 4, --t-end > 0, --re > 0, --shifting >= 0 and --transport-velocity >= 0"
                .into(),
        );
    }
    // rho0 = 1 kg/m^2 in this scene.
    let transport = (args.transport_velocity > 0.0).then_some(TransportVelocity {
        background_pressure: args.transport_velocity * args.c0 * args.c0,
        extra_stress: !args.no_extra_stress,
    });
    let consistent = (args.consistent_shifting && args.shifting > 0.0 && transport.is_none())
        .then_some(ConsistentShifting {
            coefficient: args.shifting,
            ale_terms: !args.no_ale_terms,
            ..Default::default()
        });
    let scene = TaylorGreen {
        nx: args.nx,
        re: args.re,
        c0: args.c0,
        h_over_dx: args.h_over_dx,
        kernel,
        model,
        fourth_moment: args.fourth_moment,
        kernel_correction: args.kernel_correction,
        background_pressure: args.background_pressure,
        perturbation: if args.lattice { 0.0 } else { args.perturb },
        relax_iterations: if args.lattice { 0 } else { args.relax },
        checks: StabilityChecks {
            debug_invariants: args.debug_invariants,
            ..Default::default()
        },
        transport,
        consistent,
        shifting: (args.shifting > 0.0 && transport.is_none() && consistent.is_none()).then(|| {
            ParticleShifting {
                coefficient: args.shifting,
                correct_velocity: args.velocity_correction,
                ..Default::default()
            }
        }),
        entropy,
        ..Default::default()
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
    let mut output = OutputConfig::new(&args.out)
        .every_time(args.t_end / args.rows as f64)
        .on_existing(policy);
    if args.vtk {
        output = output.vtk(VtkFormat::Zlib);
    }
    let setup_started = Instant::now();
    let mut sim = scene.build_with(Some(output), |mut b| {
        if args.half_pairs {
            b = b.add_plugin(HalfPairLoops);
        }
        if let Some(skin) = args.skin {
            b = b.add_plugin(NeighbourSkin { skin });
        }
        b
    })?;
    // Ctrl-C / SIGTERM: the step completes, the output is finished, the error names the
    // snapshot to restart from.
    sim.world_mut().insert_resource(StopRequest::on_signals()?);
    let setup = setup_started.elapsed().as_secs_f64();
    let n = sim.particle_count();
    let d0 = sim.diagnostics().clone();
    let k0 = d0.kinetic;
    let start = if scene.relax_iterations > 0 {
        format!(
            "packed start ({} iterations from a lattice perturbed by {} dx)",
            scene.relax_iterations, scene.perturbation
        )
    } else {
        "regular-lattice start".to_string()
    };
    let configuration = match (scene.transport, scene.shifting) {
        (Some(t), _) => {
            format!("paper's model + transport velocity (Adami et al. 2013) {t:?}, {start}")
        }
        (None, None) if scene.consistent.is_some() => format!(
            "paper's model + consistent shifting (Sun et al. 2019) {:?}, {start}",
            scene.consistent.unwrap()
        ),
        (None, Some(s)) => format!(
            "paper's model + shifting A = {}{}, {start}",
            s.coefficient,
            if s.correct_velocity {
                " with velocity correction"
            } else {
                ""
            }
        ),
        (None, None) => format!("paper's model, {start}"),
    };
    println!(
        "# Taylor-Green 2D: nx = {}, N = {n}, Re = {}, c0 = {}, h/dx = {}, kernel = {kernel}, model = {}, entropy = {}",
        args.nx,
        args.re,
        args.c0,
        args.h_over_dx,
        model.name(),
        scene.entropy.map_or("none (isentropic)", |e| e.name())
    );
    println!("# {configuration}");
    let short = format!(
        "{}, {} start",
        match (scene.transport, scene.shifting) {
            (Some(_), _) => format!("transport velocity F = {}", args.transport_velocity),
            (None, None) if scene.consistent.is_some() =>
                format!("consistent shifting A = {}", args.shifting),
            (None, Some(s)) => format!("shifting A = {}", s.coefficient),
            (None, None) => "no shifting".to_string(),
        },
        if scene.relax_iterations > 0 {
            "packed"
        } else {
            "lattice"
        }
    );
    println!(
        "{:>8} {:>7} {:>11} {:>11} {:>9} {:>10} {:>7} {:>11} {:>10}",
        "t", "steps", "E_k/E_k0", "exp(2bt)", "rel_err", "max|u|", "L1", "dE_int/E_k0", "dE/E_k0"
    );
    let mut samples = Vec::new();
    let mut chart = vec![Sample {
        t: 0.0,
        kinetic: 1.0,
        internal: 0.0,
        total: 1.0,
        accounted: 1.0,
    }];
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
        let l1_now = scene.l1_error(&mut sim);
        let d = sim.diagnostics();
        let exact = (2.0 * b * d.time).exp();
        let shifted_in = sim
            .world()
            .get_resource::<ShiftingWork>()
            .map_or(0.0, |w| w.total());
        let sample = Sample {
            t: d.time,
            kinetic: d.kinetic / k0,
            internal: (d.internal - d0.internal) / k0,
            total: (d.total - d0.total) / k0 + 1.0,
            accounted: (d.total - d0.total - shifted_in) / k0 + 1.0,
        };
        println!(
            "{:>8.4} {:>7} {:>11.5e} {:>11.5e} {:>9.2e} {:>10.4e} {:>7.4} {:>11.4e} {:>10.2e}",
            d.time,
            d.step,
            sample.kinetic,
            exact,
            sample.kinetic / exact - 1.0,
            d.max_speed,
            l1_now,
            sample.internal,
            sample.total - 1.0
        );
        samples.push((d.time, d.max_speed, d.kinetic));
        chart.push(sample);
    }
    progress.finish_and_clear();
    let wall = started.elapsed().as_secs_f64();
    let files = sim.finish()?;
    let steps = sim.clock().step;
    // The total energy over every step, not only the printed rows.
    let drift = sim
        .diagnostics_log()
        .iter()
        .map(|d| (d.total - d0.total).abs())
        .fold(0.0, f64::max)
        / k0;

    let shift_work = sim
        .world()
        .get_resource::<ShiftingWork>()
        .map_or(0.0, |w| w.total());
    let last_total = sim.diagnostics().total - d0.total;
    let l1 = scene.l1_error(&mut sim);
    // PySPH's decay measure: the slope of ln max|u|; and the kinetic energy's, sqrt(E_k) ~ e^{bt}.
    let slope = log_slope(&samples.iter().map(|s| (s.0, s.1)).collect::<Vec<_>>());
    let slope_ek = log_slope(
        &samples
            .iter()
            .map(|s| (s.0, s.2.sqrt()))
            .collect::<Vec<_>>(),
    );
    let rate = (n as f64 * steps as f64) / wall;
    let png = args.out.join("energy.png");
    plot(&png, &chart, b, args.t_end, args.nx, &short)?;
    println!(
        "# wrote {} Parquet files and {} under {}",
        files.len(),
        png.display(),
        args.out.display()
    );
    println!(
        "# wall {wall:.2} s, {steps} steps, {rate:.3e} particle-steps/s, {} threads; set-up (packing included) {setup:.2} s",
        rayon::current_num_threads()
    );
    let last = chart.last().expect("at least one row");
    println!(
        "# energy at t = {:.3}: kinetic {:.4} E_k0 ({:.1}% dissipated), internal +{:.4} E_k0, total {:+.2e} E_k0 (max |E - E0| over the run {drift:.2e} E_k0)",
        last.t,
        last.kinetic,
        100.0 * (1.0 - last.kinetic),
        last.internal,
        last.total - 1.0
    );
    if scene.shifting.is_some() || scene.transport.is_some() || scene.consistent.is_some() {
        println!(
            "# shifting is not conservative: it put {:+.4} E_k0 into the fluid; E - E0 - W_shift = {:+.2e} E_k0",
            shift_work / k0,
            (last_total - shift_work) / k0
        );
    }
    println!(
        "RESULT case=taylor_green nx={} t_end={} shifting={} transport_velocity={} consistent_shifting={} l1={l1:.4} decay_fit={slope:.4} decay_ek={slope_ek:.4} decay_exact={b:.4} energy_drift={drift:.3e} wall_s={wall:.2} setup_s={setup:.2} particle_steps_per_s={rate:.3e}",
        args.nx,
        args.t_end,
        scene.shifting.map_or(0.0, |s| s.coefficient),
        args.transport_velocity,
        scene.consistent.map_or(0.0, |c| c.coefficient)
    );
    Ok(())
}

/// One printed row, energies over `E_k(0)`.
struct Sample {
    t: f64,
    kinetic: f64,
    internal: f64,
    total: f64,
    /// Total less the energy the shift put in ([`ShiftingWork`]).
    accounted: f64,
}

/// Kinetic energy against the analytic decay, the internal energy gained and the total, as a
/// PNG (pure-Rust rendering, embedded font).
fn plot(
    path: &std::path::Path,
    points: &[Sample],
    b: f64,
    t_end: f64,
    nx: usize,
    configuration: &str,
) -> Result<(), Box<dyn std::error::Error>> {
    use plotters::prelude::*;
    common::register_font()?;
    common::png_chart(path, (800, 560), |root| {
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(root)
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
            .build_cartesian_2d(0.0..t_end, 0.0..1.6)?;
        chart
            .configure_mesh()
            .x_desc("t (s)")
            .y_desc("energy / E_k(0)")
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
            .label("exact kinetic exp(2bt)")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
        chart
            .draw_series(
                points
                    .iter()
                    .map(|p| Circle::new((p.t, p.kinetic), 5, RED.filled())),
            )?
            .label(format!("kinetic ({configuration})"))
            .legend(|(x, y)| Circle::new((x + 10, y), 5, RED.filled()));
        chart
            .draw_series(LineSeries::new(
                points.iter().map(|p| (p.t, p.internal)),
                BLUE.stroke_width(2),
            ))?
            .label("internal energy gained (II.12)")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE));
        chart
            .draw_series(LineSeries::new(
                points.iter().map(|p| (p.t, p.total)),
                GREEN.stroke_width(2),
            ))?
            .label("total")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], GREEN));
        if points.iter().any(|p| p.accounted != p.total) {
            let olive = RGBColor(128, 128, 0);
            chart
                .draw_series(LineSeries::new(
                    points.iter().map(|p| (p.t, p.accounted)),
                    olive.stroke_width(2),
                ))?
                .label("total less the shift's work (ShiftingWork)")
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], olive));
        }
        chart
            .configure_series_labels()
            .legend_area_size(30)
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 15))
            .draw()?;
        Ok(())
    })
}
