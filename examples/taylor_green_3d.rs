//! 3D Taylor-Green vortex at Re = 1600 (see `ecsph::validation::taylor_green_3d`): the
//! transition of a laminar vortex to decaying turbulence, against the 512^3 spectral DNS of the
//! International Workshops on High-Order CFD Methods.
//!
//! For each `--n` (particles per side): the kinetic energy per unit mass `E(t)`, its
//! dissipation rate `-dE/dt` (central differences over the output times), the model's own
//! viscous dissipation `Phi_D / M` (A.2), the internal energy gained (the entropy equation,
//! II.12) and the total. Prints `RESULT case=tgv3d n=.. t=.. E=.. eps=.. eps_model=..
//! internal=.. total=..` per output time and `RESULT case=tgv3d_peak n=.. t_peak=.. eps_peak=..
//! ..` per run; writes `energy.parquet`, `dissipation.png` and `energy.png` into `--out`
//! (default `out/taylor_green_3d`).
//!
//! ```text
//! cargo run --release --features studies --example taylor_green_3d -- --n 32 --t-end 20
//! ```

mod common;

use clap::Parser;
use common::{Column, Series, chart, write_table};
use ecsph::prelude::*;
use ecsph::systems::shifting::{ParticleShifting, ShiftingWork};
use ecsph::validation::taylor_green_3d::{
    SPECTRAL_PEAK, TaylorGreen3d, dissipation_rate, peak, total_mass,
};
use indicatif::{ProgressBar, ProgressStyle};
use std::time::Instant;

#[derive(Parser, Debug)]
#[command(about = "3D Taylor-Green vortex at Re = 1600 against the spectral DNS")]
struct Args {
    /// Particles per side, one run each.
    #[arg(long, value_delimiter = ',', default_value = "32")]
    n: Vec<usize>,
    /// End time (s, in L / U).
    #[arg(long, default_value_t = 20.0)]
    t_end: f64,
    /// Output interval (s).
    #[arg(long, default_value_t = 0.25)]
    every: f64,
    /// Reynolds number U L / nu.
    #[arg(long, default_value_t = 1600.0)]
    re: f64,
    /// Sound speed c0 (m/s); U = 1 m/s.
    #[arg(long, default_value_t = 10.0)]
    c0: f64,
    /// Smoothing length over particle spacing.
    #[arg(long, default_value_t = 1.5)]
    h_over_dx: f64,
    /// Particle shifting coefficient A (Lind et al. 2012); 0, the default, is the paper's
    /// model alone (in this flow the shift is a second dissipation: VALIDATION.md).
    #[arg(long, default_value_t = 0.0)]
    shifting: f64,
    /// Packing iterations on the perturbed starting lattice (0: the regular lattice).
    #[arg(long, default_value_t = 300)]
    relax: usize,
    /// Rayon threads (0: rayon's default).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Output directory.
    #[arg(long, default_value = "out/taylor_green_3d")]
    out: std::path::PathBuf,
}

fn main() -> std::process::ExitCode {
    common::main(|args: &Args| args.threads, run)
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    if args.n.is_empty() || args.n.iter().any(|&n| n < 8) {
        return Err("need --n values >= 8".into());
    }
    if !(args.t_end > 0.0 && args.every > 0.0 && args.re > 0.0 && args.shifting >= 0.0) {
        return Err("need --t-end > 0, --every > 0, --re > 0 and --shifting >= 0".into());
    }
    let rows = (args.t_end / args.every).round() as usize;
    let mut table: [Vec<f64>; 8] = Default::default();
    let (mut eps_series, mut e_series) = (vec![], vec![]);
    let mut lines = vec![];
    for (k, &n) in args.n.iter().enumerate() {
        let scene = TaylorGreen3d {
            n,
            re: args.re,
            c0: args.c0,
            h_over_dx: args.h_over_dx,
            shifting: (args.shifting > 0.0).then(|| ParticleShifting {
                coefficient: args.shifting,
                ..Default::default()
            }),
            perturbation: if args.relax > 0 { 0.5 } else { 0.0 },
            relax_iterations: args.relax,
            ..Default::default()
        };
        let setup = Instant::now();
        let mut sim = scene.build(None)?;
        sim.world_mut().insert_resource(StopRequest::on_signals()?);
        let setup = setup.elapsed().as_secs_f64();
        let mass = total_mass(&mut sim);
        let d0 = sim.diagnostics().clone();
        println!(
            "# n = {n}: {} particles, h/dx = {}, c0 = {}, Re = {}, setup {setup:.1} s",
            n * n * n,
            args.h_over_dx,
            args.c0,
            args.re
        );
        println!(
            "{:>7} {:>10} {:>10} {:>10} {:>10}",
            "t", "E", "eps_model", "internal", "total-E0"
        );
        let progress = ProgressBar::new(rows as u64).with_style(ProgressStyle::with_template(
            "{bar:40} t = {msg} [{elapsed}]",
        )?);
        let started = Instant::now();
        let mut samples = vec![];
        let mut rows_out = vec![];
        for row in 0..=rows {
            let t = args.every * row as f64;
            if row > 0 {
                sim.run_until(t)?;
            }
            let d = sim.diagnostics().clone();
            let shift = sim
                .world()
                .get_resource::<ShiftingWork>()
                .map_or(0.0, |w| w.total());
            let (e, model, internal) = (
                d.kinetic / mass,
                d.dissipation / mass,
                (d.internal - d0.internal) / mass,
            );
            let total = (d.total - d0.total - shift) / mass;
            samples.push((t, e));
            rows_out.push((t, e, model, internal, total));
            progress.set_position(row as u64);
            progress.set_message(format!("{t:.2}"));
            if row % 4 == 0 {
                progress.suspend(|| {
                    println!("{t:>7.2} {e:>10.5} {model:>10.3e} {internal:>10.5} {total:>10.2e}")
                });
            }
        }
        progress.finish_and_clear();
        let wall = started.elapsed().as_secs_f64();
        let steps = sim.clock().step;
        let rate = dissipation_rate(&samples);
        for ((t, e, model, internal, total), (_, eps)) in rows_out.iter().zip(&rate) {
            for (col, v) in table.iter_mut().zip([
                n as f64,
                *t,
                *e,
                *eps,
                *model,
                *internal,
                *total,
                scene.h_over_dx,
            ]) {
                col.push(v);
            }
            lines.push(format!(
                "RESULT case=tgv3d n={n} t={t:.2} E={e:.5} eps={eps:.5e} eps_model={model:.5e} \
                 internal={internal:.5} total={total:.3e}"
            ));
        }
        let (tp, ep) = peak(&rate).unwrap_or((f64::NAN, f64::NAN));
        let model_series: Vec<(f64, f64)> = rows_out.iter().map(|r| (r.0, r.2)).collect();
        let (tm, em) = peak(&model_series).unwrap_or((f64::NAN, f64::NAN));
        let drift = rows_out.iter().map(|r| r.4.abs()).fold(0.0, f64::max);
        let shift = sim
            .world()
            .get_resource::<ShiftingWork>()
            .map_or(0.0, |w| w.total())
            / mass;
        println!(
            "# n = {n}: {steps} steps in {wall:.0} s ({:.3e} particle-steps/s); -dE/dt peaks at \
             t = {tp:.2} with {ep:.5} (DNS: t = {}, {}), Phi_D / M at t = {tm:.2} with {em:.5}; \
             |total - E0 - W_shift| <= {drift:.2e} (W_shift = {shift:.2e})",
            (n * n * n) as f64 * steps as f64 / wall,
            SPECTRAL_PEAK.0,
            SPECTRAL_PEAK.1
        );
        lines.push(format!(
            "RESULT case=tgv3d_peak n={n} h_over_dx={} t_peak={tp:.3} eps_peak={ep:.5} \
             t_peak_model={tm:.3} eps_peak_model={em:.5} E_end={:.5} energy_drift={drift:.3e} \
             shift_work={shift:.3e} steps={steps} wall_s={wall:.1} setup_s={setup:.1}",
            args.h_over_dx,
            samples.last().map_or(f64::NAN, |s| s.1)
        ));
        eps_series.push(Series::line(
            format!("ecsph n = {n}: -dE/dt"),
            rate.clone(),
            3 * k + 1,
        ));
        eps_series.push(Series::line(
            format!("ecsph n = {n}: Phi_D / M"),
            model_series,
            3 * k + 2,
        ));
        e_series.push(Series::line(
            format!("ecsph n = {n}: kinetic E"),
            samples.clone(),
            3 * k + 1,
        ));
        e_series.push(Series::line(
            format!("ecsph n = {n}: internal energy gained"),
            rows_out.iter().map(|r| (r.0, r.3)).collect(),
            3 * k + 2,
        ));
        e_series.push(Series::line(
            format!("ecsph n = {n}: kinetic + internal gained"),
            rows_out.iter().map(|r| (r.0, r.1 + r.3)).collect(),
            3 * k + 3,
        ));
    }
    eps_series.push(Series::points(
        "spectral DNS 512^3: peak",
        vec![SPECTRAL_PEAK],
        0,
    ));
    std::fs::create_dir_all(&args.out)?;
    let [n, t, e, eps, model, internal, total, hdx] = table;
    write_table(
        &args.out.join("energy.parquet"),
        vec![
            Column::F64("n", n),
            Column::F64("h_over_dx", hdx),
            Column::F64("t", t),
            Column::F64("kinetic_per_mass", e),
            Column::F64("minus_dE_dt", eps),
            Column::F64("model_dissipation_per_mass", model),
            Column::F64("internal_gained_per_mass", internal),
            Column::F64("total_change_less_shift_work_per_mass", total),
        ],
    )?;
    chart(
        &args.out.join("dissipation.png"),
        &format!("3D Taylor-Green, Re = {}: dissipation rate", args.re),
        "t U / L",
        "-dE/dt (U^3 / L)",
        &eps_series,
    )?;
    chart(
        &args.out.join("energy.png"),
        &format!("3D Taylor-Green, Re = {}: energy per unit mass", args.re),
        "t U / L",
        "E (U^2)",
        &e_series,
    )?;
    println!(
        "# wrote energy.parquet, dissipation.png, energy.png under {}",
        args.out.display()
    );
    for l in lines {
        println!("{l}");
    }
    Ok(())
}
