//! The runner behind the `poiseuille` and `couette` examples: a resolution study of one
//! channel flow against its series solution.

use super::{Column, Series, chart, parse_model, write_table};
use bevy_ecs::prelude::With;
use clap::Parser;
use ecsph::prelude::*;
use ecsph::validation::channel::{Channel, ChannelFlow, Lattice};
use std::time::Instant;

#[derive(Parser, Debug)]
pub struct Args {
    /// Particles across the channel, one run each (coarse to fine).
    #[arg(long, value_delimiter = ',', default_value = "10,20,40")]
    pub ny: Vec<usize>,
    /// Comparison times (s); the last is the end of each run.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0.0225,0.045,0.1125,0.225,0.5"
    )]
    pub times: Vec<f64>,
    /// Smoothing length over particle spacing.
    #[arg(long, default_value_t = 2.0)]
    pub h_over_dx: f64,
    /// Kernel: wendland_c2, cubic_spline, quintic_spline, gaussian, wendland_c4, wendland_c6.
    #[arg(long, default_value = "wendland_c2")]
    pub kernel: String,
    /// Dissipation model: mcg, morris, lambda0.
    #[arg(long, default_value = "mcg")]
    pub model: String,
    /// Particle lattice: square, hex.
    #[arg(long, default_value = "hex")]
    pub lattice: String,
    /// Sound speed (m/s).
    #[arg(long, default_value_t = 0.02)]
    pub c0: f64,
    /// Output directory (Parquet tables of the finest run, the profile table and chart).
    #[arg(long)]
    pub out: Option<std::path::PathBuf>,
}

pub fn run(flow: ChannelFlow) -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let kernel =
        KernelKind::from_name(&args.kernel).ok_or(format!("unknown kernel `{}`", args.kernel))?;
    let model = parse_model(&args.model)?;
    let lattice = match args.lattice.as_str() {
        "square" => Lattice::Square,
        "hex" => Lattice::Hexagonal,
        other => return Err(format!("unknown lattice `{other}` (square, hex)").into()),
    };
    if args.ny.is_empty() || args.ny.iter().any(|&n| n < 4) {
        return Err("need --ny values >= 4".into());
    }
    let mut times = args.times.clone();
    times.sort_by(f64::total_cmp);
    if times.is_empty() || !(times[0] > 0.0) {
        return Err("need positive --times".into());
    }
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| std::path::PathBuf::from(format!("out/{}", flow.name())));
    let finest = *args.ny.iter().max().unwrap();
    println!(
        "# {} (Morris, Fox & Zhu 1997): L = 1e-3 m, nu = 1e-6 m^2/s, {} lattice, h/dx = {}, kernel = {kernel}, model = {}, c0 = {}",
        flow.name(),
        args.lattice,
        args.h_over_dx,
        model.name(),
        args.c0
    );
    println!("{:>5} {:>10} {:>8} {:>12}", "ny", "t", "steps", "linf_rel");
    let mut results = Vec::new();
    let mut profiles: Vec<(f64, Vec<(f64, f64)>)> = Vec::new();
    let scene_of = |ny: usize| Channel {
        h_over_dx: args.h_over_dx,
        kernel,
        model,
        c0: args.c0,
        lattice,
        nx: 12.max((3.0 * 2.0 * args.h_over_dx).ceil() as usize + 1),
        ..Channel::morris1997(flow, ny)
    };
    for &ny in &args.ny {
        let scene = scene_of(ny);
        let output = (ny == finest).then(|| {
            OutputConfig::new(&out)
                .every_time(times[0])
                .on_existing(OnExisting::Overwrite)
        });
        let mut sim = scene.build(output)?;
        let started = Instant::now();
        let mut worst: f64 = 0.0;
        let mut last = 0.0;
        for &t in &times {
            sim.run_until(t)?;
            let e = scene.linf_rel(&mut sim);
            worst = worst.max(e);
            last = e;
            println!("{ny:>5} {t:>10.4} {:>8} {e:>12.4e}", sim.clock().step);
            if ny == finest {
                let world = sim.world_mut();
                let mut p: Vec<(f64, f64)> = world
                    .query_filtered::<(&Position<D2>, &Velocity<D2>), With<Fluid>>()
                    .iter(world)
                    .map(|(r, u)| (r.0.y / scene.width, u.0.x / scene.peak()))
                    .collect();
                p.sort_by(|a, b| a.0.total_cmp(&b.0));
                profiles.push((t, p));
            }
        }
        let wall = started.elapsed().as_secs_f64();
        if ny == finest {
            sim.finish()?;
        }
        results.push((ny, worst, last, wall, sim.clock().step));
    }
    // Profiles of the finest run against the series solution.
    let scene = scene_of(finest);
    let (mut tc, mut yc, mut uc, mut ec) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut series = Vec::new();
    for (k, (t, p)) in profiles.iter().enumerate() {
        for &(y, u) in p {
            tc.push(*t);
            yc.push(y);
            uc.push(u);
            ec.push(scene.exact(y * scene.width, *t) / scene.peak());
        }
        let exact: Vec<(f64, f64)> = (0..=100)
            .map(|i| {
                let y = i as f64 / 100.0;
                (y, scene.exact(y * scene.width, *t) / scene.peak())
            })
            .collect();
        series.push(Series::line(format!("series t = {t} s"), exact, k));
        series.push(Series::points(format!("SPH t = {t} s"), p.clone(), k));
    }
    write_table(
        &out.join("profiles.parquet"),
        vec![
            Column::F64("t", tc),
            Column::F64("y_over_l", yc),
            Column::F64("u_over_peak", uc),
            Column::F64("exact_over_peak", ec),
        ],
    )?;
    let png = out.join("profiles.png");
    chart(
        &png,
        &format!("{} at ny = {finest}, {}", flow.name(), model.name()),
        "y / L",
        "u / u_peak",
        &series,
    )?;
    println!(
        "# wrote {} and profiles.parquet under {}",
        png.display(),
        out.display()
    );
    let order = (results.len() >= 2).then(|| {
        let (a, b) = (&results[results.len() - 2], &results[results.len() - 1]);
        (a.1 / b.1).ln() / (b.0 as f64 / a.0 as f64).ln()
    });
    if let Some(o) = order {
        println!("# observed order (max over times, last two resolutions): {o:.2}");
    }
    for (ny, worst, last, wall, steps) in &results {
        println!(
            "RESULT case={} ny={ny} lattice={} h_over_dx={} model={} t_end={} steps={steps} linf_rel_end={last:.4e} linf_rel={worst:.4e} wall_s={wall:.2}",
            flow.name(),
            args.lattice,
            args.h_over_dx,
            args.model,
            times[times.len() - 1],
        );
    }
    Ok(())
}
