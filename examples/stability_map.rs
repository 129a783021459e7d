//! Where each method fails: a map of stable / unstable / inaccurate runs.
//!
//! ```text
//! cargo run --release --features studies --example stability_map
//! ```
//! Sweeps the time step as a multiple of the acoustic limit (`cfl` = dt / (h/(c0+U)), the
//! limit itself being 1), h/dx, the Reynolds number and the dissipation model (MCG, Morris,
//! none) on the Taylor-Green vortex (periodic) and on a free rotating disc (free surface,
//! summation density), plus the cubic spline against Wendland C2 at large h/dx. Each run is
//! classified from what the run itself reports: `unstable` with the detected cause when it
//! stops with an error, `inaccurate` when it finishes with an error metric above a
//! threshold, `stable` otherwise. Writes `out/stability_map/runs.parquet` and
//! `out/stability_map/stability_map.png`.

mod common;

use common::{Column, write_table};

use clap::Parser;
use ecsph::prelude::*;
use ecsph::testing::hex_lattice;
use ecsph::validation::taylor_green::TaylorGreen;

#[derive(Parser, Debug)]
struct Args {
    /// Output directory.
    #[arg(long, default_value = "out/stability_map")]
    out: std::path::PathBuf,
}

#[derive(Clone, Debug)]
struct Run {
    scene: &'static str,
    model: &'static str,
    kernel: KernelKind,
    cfl: f64,
    h_over_dx: f64,
    re: f64,
    status: &'static str,
    cause: String,
    error: f64,
}

fn model_of(name: &str) -> Option<PaperDissipation> {
    match name {
        "mcg" => Some(PaperDissipation::MonaghanClearyGingold),
        "morris" => Some(PaperDissipation::Morris),
        _ => None,
    }
}

/// `b` with a linear liquid (rho0 = 1, sound speed `c0` m/s), the fixed step `dt` (s) and
/// `model`'s dissipation at viscosity `mu` (none for an inviscid name), built.
fn fixed_step(
    b: SimulationBuilder<D2>,
    c0: f64,
    dt: f64,
    model: &str,
    mu: f64,
) -> SphResult<Simulation<D2>> {
    let mut b = b
        .eos(WeaklyCompressible::linear(1.0, c0))
        .time_stepping(TimeStepping {
            fixed: Some(dt),
            ..Default::default()
        });
    if let Some(m) = model_of(model) {
        b = b.paper_dissipation(m, mu);
    }
    b.build()
}

/// A short cause code from the error the run stopped with.
fn cause_code(e: &SphError) -> String {
    let msg = e.to_string();
    let code = if msg.contains("acoustic CFL") {
        "acoustic_cfl"
    } else if msg.contains("viscous limit") {
        "viscous_limit"
    } else if msg.contains("tensile") {
        "tensile_instability"
    } else if msg.contains("compression") {
        "compression"
    } else if msg.contains("limit collapsed") {
        "dt_collapse"
    } else if msg.contains("energy") {
        "energy_created"
    } else if matches!(e, SphError::OutsideDomain { .. }) {
        "left_domain"
    } else {
        "other"
    };
    code.to_string()
}

const T_END: f64 = 0.3;

fn taylor_green(model: &'static str, kernel: KernelKind, cfl: f64, h_over_dx: f64, re: f64) -> Run {
    let nx = 24;
    let scene = TaylorGreen {
        nx,
        re,
        h_over_dx,
        kernel,
        model: model_of(model).unwrap_or_default(),
        ..Default::default()
    };
    let limit = h_over_dx / nx as f64 / (scene.c0 + 1.0);
    let result = (|| -> SphResult<f64> {
        let dx = 1.0 / nx as f64;
        let b = Simulation::<D2>::builder()
            .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
            .kernel(kernel, h_over_dx * dx);
        let mut sim = fixed_step(b, scene.c0, cfl * limit, model, 1.0 / re)?;
        sim.spawn_fluid(&ecsph::testing::lattice::<D2>([nx, nx, 1], dx), dx, |r| {
            scene.velocity(r, 0.0)
        });
        sim.calibrate_masses(1.0)?;
        sim.run_steps((T_END / (cfl * limit)).ceil() as u64)?;
        // Inviscid runs are compared with the viscous exact solution at the same Re.
        Ok(scene.l1_error(&mut sim))
    })();
    let run = Run::of("taylor_green", model, kernel);
    Run {
        cfl,
        h_over_dx,
        re,
        ..run
    }
    .classified(result, 0.2)
}

fn disc(model: &'static str, cfl: f64, h_over_dx: f64) -> Run {
    let dx = 0.04;
    let (c0, re) = (10.0, 100.0);
    let limit = h_over_dx * dx / (c0 + 0.5);
    let result = (|| -> SphResult<f64> {
        let b = Simulation::<D2>::builder().kernel(KernelKind::WendlandC2, h_over_dx * dx);
        let mut sim = fixed_step(b, c0, cfl * limit, model, 0.5 / re)?;
        let pts: Vec<DVec2> = hex_lattice(30, 34, dx)
            .into_iter()
            .map(|p| p - DVec2::new(0.6, 0.5))
            .filter(|p| p.length() < 0.5)
            .collect();
        sim.spawn_fluid(&pts, dx, |r| DVec2::new(-r.y, r.x));
        sim.calibrate_masses(1.0)?;
        sim.initialize()?;
        let (k0, l0) = (
            sim.diagnostics().kinetic,
            sim.diagnostics().angular_momentum.z,
        );
        sim.run_steps((T_END / (cfl * limit)).ceil() as u64)?;
        let d = sim.diagnostics();
        // Rigid rotation: kinetic energy and angular momentum should both stay.
        Ok((d.kinetic / k0 - 1.0)
            .abs()
            .max((d.angular_momentum.z / l0 - 1.0).abs()))
    })();
    // Rigid rotation does not deform the fluid: in the continuum neither E_k nor L changes,
    // so a 1% change in 0.3 s is the method's error, not physics.
    let run = Run::of("rotating_disc", model, KernelKind::WendlandC2);
    Run {
        cfl,
        h_over_dx,
        re,
        ..run
    }
    .classified(result, 0.01)
}

impl Run {
    /// A run not yet classified.
    fn of(scene: &'static str, model: &'static str, kernel: KernelKind) -> Self {
        Self {
            scene,
            model,
            kernel,
            cfl: f64::NAN,
            h_over_dx: f64::NAN,
            re: f64::NAN,
            status: "",
            cause: String::new(),
            error: f64::NAN,
        }
    }

    /// The verdict on the run's L1 error: stable within `threshold`, inaccurate beyond it,
    /// unstable with the cause of the error it stopped with.
    fn classified(self, result: SphResult<f64>, threshold: f64) -> Self {
        let (status, cause, error) = match result {
            Ok(e) if e.is_finite() && e <= threshold => ("stable", "none".to_string(), e),
            Ok(e) => ("inaccurate", "none".to_string(), e),
            Err(e) => ("unstable", cause_code(&e), f64::NAN),
        };
        Self {
            status,
            cause,
            error,
            ..self
        }
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    common::init_logging();
    let args = Args::parse();
    std::fs::create_dir_all(&args.out)?;
    let cfls = [0.25, 0.5, 1.0, 1.5, 2.0, 4.0];
    let mut runs = Vec::new();
    for model in ["mcg", "morris", "none"] {
        for h in [1.3, 2.0] {
            for re in [100.0, 1000.0] {
                for &cfl in &cfls {
                    runs.push(taylor_green(model, KernelKind::WendlandC2, cfl, h, re));
                }
            }
            for &cfl in &cfls {
                runs.push(disc(model, cfl, h));
            }
        }
    }
    for kernel in [KernelKind::WendlandC2, KernelKind::CubicSpline] {
        for h in [2.5, 3.0] {
            runs.push(taylor_green("mcg", kernel, 0.25, h, 100.0));
        }
    }
    write(&args.out.join("runs.parquet"), &runs)?;
    plot(&args.out.join("stability_map.png"), &runs)?;
    println!(
        "# wrote {}/runs.parquet and stability_map.png",
        args.out.display()
    );
    for r in &runs {
        println!(
            "RESULT case=stability scene={} model={} kernel={} cfl={} h_over_dx={} re={} status={} cause={} error={:.3e}",
            r.scene,
            r.model,
            r.kernel.name(),
            r.cfl,
            r.h_over_dx,
            r.re,
            r.status,
            r.cause,
            r.error
        );
    }
    Ok(())
}

fn write(path: &std::path::Path, runs: &[Run]) -> Result<(), Box<dyn std::error::Error>> {
    let s = |f: &dyn Fn(&Run) -> String| runs.iter().map(f).collect::<Vec<_>>();
    let n = |f: &dyn Fn(&Run) -> f64| runs.iter().map(f).collect::<Vec<_>>();
    write_table(
        path,
        vec![
            Column::Str("scene", s(&|r| r.scene.into())),
            Column::Str("model", s(&|r| r.model.into())),
            Column::Str("kernel", s(&|r| r.kernel.name().into())),
            Column::F64("cfl", n(&|r| r.cfl)),
            Column::F64("h_over_dx", n(&|r| r.h_over_dx)),
            Column::F64("re", n(&|r| r.re)),
            Column::Str("status", s(&|r| r.status.into())),
            Column::Str("cause", s(&|r| r.cause.clone())),
            Column::F64("error", n(&|r| r.error)),
        ],
    )
}

fn plot(path: &std::path::Path, runs: &[Run]) -> Result<(), Box<dyn std::error::Error>> {
    use plotters::prelude::*;
    common::register_font()?;
    let mut rows: Vec<String> = Vec::new();
    let row_of = |r: &Run| {
        format!(
            "{} {} {} h/dx {} Re {}",
            r.scene,
            r.model,
            r.kernel.name(),
            r.h_over_dx,
            r.re
        )
    };
    for r in runs {
        let key = row_of(r);
        if !rows.contains(&key) {
            rows.push(key);
        }
    }
    common::png_chart(path, (1100, 60 + 26 * rows.len() as u32), |root| {
        root.fill(&WHITE)?;
        let labels = rows.clone();
        let mut chart = ChartBuilder::on(root)
            .caption(
                "Stability map (green stable, orange inaccurate, red unstable)",
                ("sans-serif", 20),
            )
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(420)
            .build_cartesian_2d(
                (0.2f64..9.0).log_scale(),
                -0.5f64..(rows.len() as f64 - 0.5),
            )?;
        chart
            .configure_mesh()
            .x_desc("dt / (h / (c0 + U))")
            .x_labels(12)
            .y_labels(rows.len())
            .y_label_formatter(&|y| labels.get(y.round() as usize).cloned().unwrap_or_default())
            .label_style(("sans-serif", 13))
            .draw()?;
        for r in runs {
            let y = rows.iter().position(|k| *k == row_of(r)).unwrap() as f64;
            let color = match r.status {
                "stable" => GREEN,
                "inaccurate" => RGBColor(255, 150, 0),
                _ => RED,
            };
            chart.draw_series(std::iter::once(Circle::new((r.cfl, y), 8, color.filled())))?;
            if r.status == "unstable" {
                chart.draw_series(std::iter::once(Text::new(
                    r.cause.clone(),
                    (r.cfl * 1.12, y + 0.3),
                    ("sans-serif", 11),
                )))?;
            }
        }
        Ok(())
    })
}
