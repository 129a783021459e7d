//! Viscous standing wave on deep water (Colagrossi et al.): the decay of the wave's kinetic
//! energy maxima (every half period; located on a fine sampling and refined by a parabola,
//! so that the discrete wave's own frequency does not bias them) against linear theory, `exp(-4 nu k^2 t)` (amplitude
//! `exp(-2 nu k^2 t)`), for MCG and
//! Morris and for the free-surface density treatments (see
//! `ecsph::validation::standing_wave`). The ratio `nu_eff / nu` of the fitted to the
//! theoretical rate is the result: 1 is exact.
//!
//! Writes the energy histories (`energy.parquet`), `energy.png` and the particle tables of
//! the first configuration into `--out` (default `out/standing_wave`).
//!
//! ```text
//! cargo run --release --features studies --example standing_wave -- --n-wavelength 40 --periods 5
//! ```

mod common;

use clap::Parser;
use common::{Column, Series, chart, parse_model, write_table};
use ecsph::prelude::*;
use ecsph::validation::elliptical_drop::DropDensity;
use ecsph::validation::standing_wave::{StandingWave, fit_rate};
use std::time::Instant;

#[derive(Parser, Debug)]
struct Args {
    /// Particles per wavelength (and per depth: H = lambda).
    #[arg(long, default_value_t = 40)]
    n_wavelength: usize,
    /// Smoothing length over particle spacing.
    #[arg(long, default_value_t = 2.0)]
    h_over_dx: f64,
    /// Wave periods to run.
    #[arg(long, default_value_t = 5.0)]
    periods: f64,
    /// Kinematic viscosity (m^2/s).
    #[arg(long, default_value_t = 1e-3)]
    nu: f64,
    /// Dissipation models: mcg, morris, lambda0; `+m4` adds the fourth-moment correction
    /// (e.g. `mcg+m4`).
    #[arg(long, value_delimiter = ',', default_value = "mcg,morris")]
    models: Vec<String>,
    /// Density treatments: calibrated, continuity (delta 0.1), continuity0.
    #[arg(long, value_delimiter = ',', default_value = "calibrated")]
    density: Vec<String>,
    /// Output directory.
    #[arg(long, default_value = "out/standing_wave")]
    out: std::path::PathBuf,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    common::init_logging();
    let args = Args::parse();
    if args.n_wavelength < 8 || !(args.periods > 0.0) || !(args.nu > 0.0) {
        return Err("need --n-wavelength >= 8, --periods > 0, --nu > 0".into());
    }
    let mut configs = Vec::new();
    for d in &args.density {
        let density = match d.as_str() {
            "calibrated" => DropDensity::CalibratedSummation,
            "summation" => DropDensity::Summation,
            "continuity" => DropDensity::Continuity(0.1),
            "continuity0" => DropDensity::Continuity(0.0),
            other => return Err(format!("unknown density `{other}`").into()),
        };
        for m in &args.models {
            let (name, corrected) = match m.strip_suffix("+m4") {
                Some(base) => (base, true),
                None => (m.as_str(), false),
            };
            configs.push((m.clone(), (parse_model(name)?, corrected), density));
        }
    }
    let probe = StandingWave {
        nu: args.nu,
        ..Default::default()
    };
    let period = 2.0 * std::f64::consts::PI / probe.omega();
    let t_end = args.periods * period;
    // 32 samples per period; the kinetic energy peaks about every half period.
    let samples = (32.0 * args.periods).ceil() as usize;
    println!(
        "# standing wave: lambda = H = 1 m, a0 = 0.01 m, nu = {} m^2/s, T = {period:.4} s, {} per wavelength, h/dx = {}; theory 2 nu k^2 = {:.5} 1/s",
        args.nu,
        args.n_wavelength,
        args.h_over_dx,
        0.5 * probe.energy_decay()
    );
    let (mut cm, mut ct, mut ce) = (vec![], vec![], vec![]);
    let mut series = Vec::new();
    let mut results = Vec::new();
    for (k, (model_name, model, density)) in configs.iter().enumerate() {
        let scene = StandingWave {
            n_wavelength: args.n_wavelength,
            h_over_dx: args.h_over_dx,
            model: model.0,
            fourth_moment: model.1,
            density: *density,
            nu: args.nu,
            ..Default::default()
        };
        let label = format!("{model_name}/{}", density.name());
        let output = (k == 0).then(|| {
            OutputConfig::new(&args.out)
                .every_time(period / 4.0)
                .on_existing(OnExisting::Overwrite)
        });
        let mut sim = scene.build(output)?;
        let started = Instant::now();
        let mut history = vec![(0.0, 1.0)];
        let mut stopped = None;
        for s in 1..=samples {
            let t = t_end * s as f64 / samples as f64;
            if let Err(e) = sim.run_until(t) {
                stopped = Some(e.to_string());
                break;
            }
            let e = scene.mode_amplitude(&mut sim).abs();
            history.push((t, e));
            cm.push(label.clone());
            ct.push(t);
            ce.push(e);
        }
        let wall = started.elapsed().as_secs_f64();
        sim.finish()?;
        let fit = peaks(&history);
        if std::env::var_os("SW_DEBUG").is_some() {
            eprintln!("{label} peaks {fit:?}");
        }
        let ratio = if fit.len() >= 3 {
            -2.0 * fit_rate(&fit) / scene.energy_decay()
        } else {
            f64::NAN
        };
        println!(
            "{label:>36}: nu_eff/nu = {ratio:.4}, last maximum {:.4} (theory {:.4}), {} steps, {wall:.1} s{}",
            fit.last().map_or(f64::NAN, |p| p.1),
            (-0.5 * scene.energy_decay() * fit.last().map_or(0.0, |p| p.0)).exp(),
            sim.clock().step,
            stopped
                .as_ref()
                .map_or(String::new(), |e| format!(", stopped: {e}"))
        );
        series.push(Series::line(label.clone(), history, k + 1));
        series.push(Series::points(
            format!("{label} maxima"),
            fit.clone(),
            k + 1,
        ));
        results.push((
            model_name.clone(),
            density.name(),
            ratio,
            wall,
            stopped.is_some(),
        ));
    }
    let theory: Vec<(f64, f64)> = (0..=100)
        .map(|i| {
            let t = t_end * i as f64 / 100.0;
            (t, (-0.5 * probe.energy_decay() * t).exp())
        })
        .collect();
    series.insert(0, Series::line("linear theory exp(-2 nu k^2 t)", theory, 0));
    write_table(
        &args.out.join("energy.parquet"),
        vec![
            Column::Str("config", cm),
            Column::F64("t", ct),
            Column::F64("mode_amplitude", ce),
        ],
    )?;
    let png = args.out.join("energy.png");
    chart(
        &png,
        &format!("viscous standing wave, nu = {}", args.nu),
        "t (s)",
        "|mode amplitude|",
        &series,
    )?;
    println!(
        "# wrote {} and energy.parquet under {}",
        png.display(),
        args.out.display()
    );
    for (model, density, ratio, wall, stopped) in results {
        println!(
            "RESULT case=standing_wave model={model} density={density} n_wavelength={} h_over_dx={} nu={} periods={} nu_eff_over_nu={ratio:.4} stopped={stopped} wall_s={wall:.2}",
            args.n_wavelength, args.h_over_dx, args.nu, args.periods
        );
    }
    Ok(())
}

/// The local maxima of a sampled series (the start included), each refined by the parabola
/// through it and its two neighbours.
fn peaks(samples: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut out = vec![samples[0]];
    for w in samples.windows(3) {
        let ((t0, y0), (t1, y1), (_, y2)) = (w[0], w[1], w[2]);
        if y1 > y0 && y1 >= y2 {
            let h = t1 - t0;
            let (a, b) = (0.5 * (y0 - 2.0 * y1 + y2) / (h * h), 0.5 * (y2 - y0) / h);
            let dt = if a < 0.0 { -b / (2.0 * a) } else { 0.0 };
            out.push((t1 + dt, y1 + b * dt + a * dt * dt));
        }
    }
    out
}
