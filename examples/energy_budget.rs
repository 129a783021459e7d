//! Energy budget with viscous heating (II.7-II.12): the kinetic energy MCG dissipates
//! reappears as internal energy through the entropy equation, so total energy is constant up
//! to the second-order time-integration error.
//!
//! ```text
//! cargo run --release --features studies --example energy_budget
//! ```
//! Scene: periodic unit box, 2D, Taylor-Green velocity field (U = 1 m/s), rho0 = 1, c0 = 10,
//! mu = 0.02 (Re = 50), pairwise-split heating; `c_v = 1 J/(kg K)` so that the internal
//! energy's change is visible next to its absolute value. Writes
//! `out/energy_budget/budget.parquet` and `out/energy_budget/energy_budget.png` (the budget
//! over time, and the energy error against dt).

mod common;

use common::{Column, write_table};

use clap::Parser;
use ecsph::prelude::*;
use ecsph::testing::lattice;
use std::f64::consts::PI;

#[derive(Parser, Debug)]
struct Args {
    /// Particles per side.
    #[arg(long, default_value_t = 32)]
    nx: usize,
    /// Simulated time (s).
    #[arg(long, default_value_t = 0.5)]
    t_end: f64,
    /// Output directory.
    #[arg(long, default_value = "out/energy_budget")]
    out: std::path::PathBuf,
}

fn scene(nx: usize, fixed_dt: Option<f64>) -> SphResult<Simulation<D2>> {
    let dx = 1.0 / nx as f64;
    let mut sim = Simulation::<D2>::builder()
        .name("energy_budget")
        .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
        .kernel(KernelKind::WendlandC2, 1.5 * dx)
        .eos(WeaklyCompressible::linear(1.0, 10.0).with_thermal(1.0, 1.0, 0.0))
        .dissipation(MonaghanClearyGingold::new(0.02))
        .entropy(EntropyForm::PairwiseSplit)
        .time_stepping(TimeStepping {
            fixed: fixed_dt,
            ..Default::default()
        })
        .build()?;
    sim.spawn_fluid(&lattice::<D2>([nx, nx, 1], dx), dx, |r| {
        let (x, y) = (2.0 * PI * r.x, 2.0 * PI * r.y);
        DVec2::new(-x.cos() * y.sin(), x.sin() * y.cos())
    });
    sim.calibrate_masses(1.0)?;
    Ok(sim)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    common::init_logging();
    let args = Args::parse();
    std::fs::create_dir_all(&args.out)?;
    // The budget at the adaptive step.
    let mut sim = scene(args.nx, None)?;
    sim.run_until(args.t_end)?;
    let log = sim.diagnostics_log().to_vec();
    let (k0, i0, e0) = (log[0].kinetic, log[0].internal, log[0].total);
    let mut dissipated = vec![0.0];
    for w in log.windows(2) {
        let prev = *dissipated.last().unwrap();
        dissipated
            .push(prev + 0.5 * (w[0].dissipation + w[1].dissipation) * (w[1].time - w[0].time));
    }
    println!(
        "{:>8} {:>14} {:>14} {:>14} {:>14}",
        "t", "E_k lost", "internal gain", "int Phi_D dt", "E - E0"
    );
    for (d, q) in log.iter().zip(&dissipated).step_by((log.len() / 10).max(1)) {
        println!(
            "{:>8.4} {:>14.6e} {:>14.6e} {:>14.6e} {:>14.3e}",
            d.time,
            k0 - d.kinetic,
            d.internal - i0,
            q,
            d.total - e0
        );
    }
    let last = log.last().unwrap();
    println!(
        "# kinetic energy dissipated: {:.1}% of E_k(0); |E - E0| max {:.3e} of E_k(0)",
        100.0 * (1.0 - last.kinetic / k0),
        log.iter().map(|d| (d.total - e0).abs()).fold(0.0, f64::max) / k0
    );

    // Energy error against a fixed dt.
    let dt0 = 0.25 * 1.5 / args.nx as f64 / 11.0;
    let mut sweep = Vec::new();
    for f in [2.0, 1.0, 0.5, 0.25] {
        let dt = dt0 * f;
        let mut s = scene(args.nx, Some(dt))?;
        s.run_steps((args.t_end / dt).round() as u64)?;
        let l = s.diagnostics_log();
        let err = l
            .iter()
            .map(|d| (d.total - l[0].total).abs())
            .fold(0.0, f64::max)
            / l[0].kinetic;
        println!("dt = {dt:.3e}: max |E - E0| / E_k(0) = {err:.3e}");
        sweep.push((dt, err));
    }
    let order = (sweep[0].1 / sweep[3].1).ln() / (sweep[0].0 / sweep[3].0).ln();
    println!("# observed order {order:.2}");

    let path = args.out.join("budget.parquet");
    write_table(
        &path,
        vec![
            Column::F64("time", log.iter().map(|d| d.time).collect()),
            Column::F64("kinetic", log.iter().map(|d| d.kinetic).collect()),
            Column::F64("internal", log.iter().map(|d| d.internal).collect()),
            Column::F64("total", log.iter().map(|d| d.total).collect()),
            Column::F64("dissipation", log.iter().map(|d| d.dissipation).collect()),
            Column::F64("dissipated", dissipated.clone()),
        ],
    )?;
    plot(
        &args.out.join("energy_budget.png"),
        &log,
        &dissipated,
        &sweep,
    )?;
    println!(
        "# wrote {}/budget.parquet and energy_budget.png",
        args.out.display()
    );
    for (dt, err) in &sweep {
        println!(
            "RESULT case=energy_budget nx={} dt={dt:.4e} max_rel_error={err:.3e}",
            args.nx
        );
    }
    println!("RESULT case=energy_budget nx={} order={order:.3}", args.nx);
    Ok(())
}

fn plot(
    path: &std::path::Path,
    log: &[Diagnostics],
    dissipated: &[f64],
    sweep: &[(f64, f64)],
) -> Result<(), Box<dyn std::error::Error>> {
    use plotters::prelude::*;
    common::register_font()?;
    common::png_chart(path, (1200, 500), |root| {
        root.fill(&WHITE)?;
        let (left, right) = root.split_horizontally(600);
        let (k0, i0, e0) = (log[0].kinetic, log[0].internal, log[0].total);
        let t_end = log.last().unwrap().time;
        let mut c = ChartBuilder::on(&left)
            .caption("Energy budget (relative to E_k(0))", ("sans-serif", 20))
            .margin(14)
            .x_label_area_size(44)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..t_end, -0.05..1.05)?;
        c.configure_mesh()
            .x_desc("t (s)")
            .label_style(("sans-serif", 15))
            .draw()?;
        let lines: [(&str, RGBColor, Vec<(f64, f64)>); 4] = [
            (
                "kinetic E_k / E_k(0)",
                BLACK,
                log.iter().map(|d| (d.time, d.kinetic / k0)).collect(),
            ),
            (
                "internal gain (compression + heat)",
                RED,
                log.iter()
                    .map(|d| (d.time, (d.internal - i0) / k0))
                    .collect(),
            ),
            (
                "int Phi_D dt",
                BLUE,
                log.iter()
                    .zip(dissipated)
                    .map(|(d, q)| (d.time, q / k0))
                    .collect(),
            ),
            (
                "E - E(0)",
                GREEN,
                log.iter().map(|d| (d.time, (d.total - e0) / k0)).collect(),
            ),
        ];
        for (name, color, pts) in lines {
            c.draw_series(LineSeries::new(pts, color.stroke_width(2)))?
                .label(name)
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
                });
        }
        c.configure_series_labels()
            .legend_area_size(30)
            .position(SeriesLabelPosition::MiddleRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()?;
        let (xmin, xmax) = (sweep.last().unwrap().0 * 0.7, sweep[0].0 * 1.4);
        let (ymin, ymax) = (sweep.last().unwrap().1 * 0.5, sweep[0].1 * 2.0);
        let mut c = ChartBuilder::on(&right)
            .caption("max |E - E(0)| / E_k(0) against dt", ("sans-serif", 20))
            .margin(14)
            .x_label_area_size(44)
            .y_label_area_size(70)
            .build_cartesian_2d((xmin..xmax).log_scale(), (ymin..ymax).log_scale())?;
        c.configure_mesh()
            .x_desc("dt (s)")
            .label_style(("sans-serif", 15))
            .draw()?;
        c.draw_series(sweep.iter().map(|&p| Circle::new(p, 5, RED.filled())))?
            .label("measured")
            .legend(|(x, y)| Circle::new((x + 10, y), 5, RED.filled()));
        let (d0, e0) = sweep[0];
        c.draw_series(LineSeries::new(
            sweep.iter().map(|&(d, _)| (d, e0 * (d / d0).powi(2))),
            BLACK,
        ))?
        .label("slope 2")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
        c.configure_series_labels()
            .legend_area_size(30)
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()?;
        Ok(())
    })
}
