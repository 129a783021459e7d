//! 2D dam break: a water column `a` wide and `2a` high collapsing in a tank `4a` long (see
//! `ecsph::validation::dam_break`), for one or more column sizes `a`.
//!
//! Prints one line per output time, `RESULT case=dam_break a=.. T=.. front=.. p_probe=..`,
//! with `T = t sqrt(2 g / a)`, `front` the surge front's distance from the left wall over `a`
//! and `p_probe` the right-wall probe pressure over `rho0 g a`. Writes the particle tables of
//! the first `a`, `probes.parquet` (every `a`, every output time) and `front.png` (against
//! Martin & Moyce 1952) into `--out` (default `out/dam_break`).
//!
//! ```text
//! cargo run --release --features studies --example dam_break -- --a 1,0.05715 --n 40
//! ```

mod common;

use clap::Parser;
use common::{Column, Series, Style, chart, write_table};
use ecsph::prelude::*;
use ecsph::validation::dam_break::{DamBreak, MARTIN_MOYCE_1952};
use indicatif::{ProgressBar, ProgressStyle};
use std::time::Instant;

#[derive(Parser, Debug)]
struct Args {
    /// Column widths a (m), one run each.
    #[arg(long, value_delimiter = ',', default_value = "1,0.05715")]
    a: Vec<f64>,
    /// Particles across the column width.
    #[arg(long, default_value_t = 40)]
    n: usize,
    /// Last output time T = t sqrt(2 g / a) (the front reaches the right wall near T = 3;
    /// later times show the impact on the wall probe).
    #[arg(long, default_value_t = 6.0)]
    t_max: f64,
    /// Output interval in T.
    #[arg(long, default_value_t = 0.25)]
    every: f64,
    /// Output directory.
    #[arg(long, default_value = "out/dam_break")]
    out: std::path::PathBuf,
    /// Each snapshot also as VTK for ParaView (`vtk/*.vtu`, opened through `particles.pvd`).
    #[arg(long)]
    vtk: bool,
}

fn main() -> std::process::ExitCode {
    common::exit(run())
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    common::init_logging();
    let args = Args::parse();
    if args.a.is_empty() || args.a.iter().any(|a| !(*a > 0.0)) || args.n < 4 {
        return Err("need positive --a values and --n >= 4".into());
    }
    if !(args.t_max > 0.0 && args.every > 0.0) {
        return Err("need --t-max > 0 and --every > 0".into());
    }
    let rows = (args.t_max / args.every).round() as usize;
    let (mut ca, mut ct, mut cf, mut cp) = (vec![], vec![], vec![], vec![]);
    let mut series = Vec::new();
    let mut lines = Vec::new();
    for (k, &a) in args.a.iter().enumerate() {
        let scene = DamBreak {
            a,
            n: args.n,
            ..Default::default()
        };
        let output = (k == 0).then(|| {
            let o = OutputConfig::new(&args.out)
                .every_time(scene.time_of(args.every))
                .on_existing(OnExisting::Overwrite);
            if args.vtk { o.vtk(VtkFormat::Zlib) } else { o }
        });
        let mut sim = scene.build(output)?;
        // Ctrl-C / SIGTERM: the step completes, the output is finished, the error names the
        // snapshot to restart from.
        sim.world_mut().insert_resource(StopRequest::on_signals()?);
        println!(
            "# dam break a = {a} m: {} fluid particles, dx = {:.4e} m, c0 = {:.3} m/s",
            sim.particle_count(),
            scene.dx(),
            scene.c0()
        );
        println!(
            "{:>8} {:>10} {:>10} {:>8}",
            "T", "front/a", "p/(rho g a)", "steps"
        );
        let progress = ProgressBar::new(rows as u64).with_style(ProgressStyle::with_template(
            "{bar:40} T = {msg} [{elapsed}]",
        )?);
        let started = Instant::now();
        let mut front = vec![];
        for row in 0..=rows {
            let big_t = args.every * row as f64;
            if row > 0 {
                sim.run_until(scene.time_of(big_t))?;
            }
            let (f, p) = (scene.front(&mut sim), scene.probe(&mut sim));
            progress.set_position(row as u64);
            progress.set_message(format!("{big_t:.2}"));
            println!("{big_t:>8.3} {f:>10.4} {p:>10.4} {:>8}", sim.clock().step);
            ca.push(a);
            ct.push(big_t);
            cf.push(f);
            cp.push(p);
            front.push((big_t, f));
            lines.push(format!(
                "RESULT case=dam_break a={a} n={} T={big_t:.3} front={f:.4} p_probe={p:.4}",
                args.n
            ));
        }
        progress.finish_and_clear();
        let n = sim.particle_count();
        let steps = sim.clock().step;
        let wall = started.elapsed().as_secs_f64();
        sim.finish()?;
        let (inside, corrected, deepest) = scene.wall_corrections(&sim);
        println!(
            "# a = {a}: {steps} steps in {wall:.1} s, {:.3e} particle-steps/s; {inside} fluid \
             particles found inside walls over the run, {corrected} put back on the surface \
             (deepest {:.2e} dx)",
            n as f64 * steps as f64 / wall,
            deepest / scene.dx()
        );
        lines.push(format!(
            "RESULT case=dam_break_walls a={a} n={} T_max={} steps={steps} inside={inside} \
             corrected={corrected} depth_max_over_dx={:.3e}",
            args.n,
            args.t_max,
            deepest / scene.dx()
        ));
        // The energy balance: what gravity released, where it went, and what the walls did
        // (the scene has no heating, so the dissipated energy leaves the balance).
        let first = sim
            .world()
            .resource::<DiagnosticsLog>()
            .first()
            .cloned()
            .unwrap_or_default();
        let d = sim.diagnostics().clone();
        lines.push(format!(
            "RESULT case=dam_break_energy a={a} n={} T_max={} released={:.4e} kinetic={:.4e} \
             wall_work={:.4e} balance={:.4e}",
            args.n,
            args.t_max,
            first.potential - d.potential,
            d.kinetic,
            d.wall_work,
            (d.total - d.wall_work) - (first.total - first.wall_work)
        ));
        series.push(Series {
            label: format!("ecsph, a = {a} m"),
            points: front,
            style: Style::Line,
            color: k + 1,
        });
    }
    series.push(Series {
        label: "Martin & Moyce 1952 (n^2 = 2, a = 2.25 in)".into(),
        points: MARTIN_MOYCE_1952.to_vec(),
        style: Style::Points,
        color: 0,
    });
    write_table(
        &args.out.join("probes.parquet"),
        vec![
            Column::F64("a", ca),
            Column::F64("T", ct),
            Column::F64("front_over_a", cf),
            Column::F64("p_probe_over_rho_g_a", cp),
        ],
    )?;
    let png = args.out.join("front.png");
    chart(
        &png,
        &format!("dam break surge front, {} particles across a", args.n),
        "T = t sqrt(2 g / a)",
        "front / a",
        &series,
    )?;
    println!(
        "# wrote {} and probes.parquet under {}",
        png.display(),
        args.out.display()
    );
    for l in lines {
        println!("{l}");
    }
    Ok(())
}
