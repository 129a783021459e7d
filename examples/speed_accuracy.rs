//! Speed against accuracy on the 2D Taylor-Green vortex (Re = 100, t = 0.5): a sweep over
//! resolution, kernel, h/dx and the start (regular lattice, lattice with particle shifting
//! A = 12, packed arrangement, packed with A = 0.25, and the last with the fourth-moment
//! correction of the MCG pairs (`FourthMomentCorrected`): `start`, `shifting` and
//! `fourth_moment` columns), each
//! run's L1 velocity error against its
//! wall time, with the Pareto front marked and PySPH's measured points (1.0b2, 1 thread, same
//! machine type) as labelled markers.
//!
//! Writes `points.parquet` and `pareto.png` into `--out` (default `out/speed_accuracy`).
//!
//! ```text
//! cargo run --release --features studies --example speed_accuracy -- --threads 1
//! cargo run --release --features studies --example speed_accuracy -- --nx 200 --kernels wendland_c2:2
//! python3 examples/peers/peers.py --taylor-green-points pysph.csv   # PySPH on this machine
//! cargo run --release --features studies --example speed_accuracy -- --pysph pysph.csv
//! ```

mod common;

use clap::Parser;
use common::{Column, write_table};
use ecsph::prelude::*;
use ecsph::systems::shifting::{ConsistentShifting, ParticleShifting};
use ecsph::validation::taylor_green::TaylorGreen;
use std::time::Instant;

#[derive(Parser, Debug)]
struct Args {
    /// Rayon threads (the PySPH points are 1 thread).
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Resolutions (particles per side).
    #[arg(long, value_delimiter = ',', default_value = "25,50,100")]
    nx: Vec<usize>,
    /// Kernels with their h/dx, `kernel:h_over_dx`.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "wendland_c2:1.3,wendland_c2:1.5,wendland_c2:2,quintic_spline:1,cubic_spline:1.3,wendland_c4:2.5,wendland_c6:3"
    )]
    kernels: Vec<String>,
    /// End time (s).
    #[arg(long, default_value_t = 0.5)]
    t_end: f64,
    /// Output directory.
    #[arg(long, default_value = "out/speed_accuracy")]
    out: std::path::PathBuf,
    /// PySPH's points from a run on this machine, a CSV `label,l1,wall_s` with a header
    /// (`python3 examples/peers/peers.py --taylor-green-points FILE` writes one): they replace
    /// the built-in points in the chart.
    #[arg(long)]
    pysph: Option<std::path::PathBuf>,
}

struct Point {
    label: String,
    nx: usize,
    kernel: String,
    h_over_dx: f64,
    shifting: f64,
    start: &'static str,
    fourth_moment: bool,
    /// The shift as a velocity with its momentum terms (`ConsistentShifting`) instead of a
    /// displacement.
    consistent: bool,
    l1: f64,
    wall: f64,
    particle_steps: f64,
}

/// PySPH 1.0b2, 1 thread, t = 0.5, `(label, L1, wall s)`: the chart's reference points when
/// no `--pysph` file is given (measured on an earlier processor of this machine type, an
/// Intel one; rerun with `--pysph` to compare on the same machine).
const PYSPH: [(&str, f64, f64); 4] = [
    ("PySPH edac nx=25", 0.022, 6.6),
    ("PySPH edac nx=50", 0.061, 29.8),
    ("PySPH edac nx=100", 0.0173, 163.6),
    ("PySPH tvf nx=50", 0.43, 24.3),
];

/// Reads `label,l1,wall_s` rows (after a header line) of PySPH's measured points.
fn read_pysph(path: &std::path::Path) -> Result<Vec<(String, f64, f64)>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut out = Vec::new();
    for (k, line) in text.lines().enumerate().skip(1) {
        if line.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let bad = || format!("{}:{}: expected `label,l1,wall_s`", path.display(), k + 1);
        let [label, l1, wall] = fields[..] else {
            return Err(bad());
        };
        let (l1, wall): (f64, f64) = (
            l1.parse().map_err(|_| bad())?,
            wall.parse().map_err(|_| bad())?,
        );
        if !(l1 > 0.0 && wall > 0.0 && l1.is_finite() && wall.is_finite()) {
            return Err(format!(
                "{}:{}: L1 and wall time must be positive",
                path.display(),
                k + 1
            ));
        }
        out.push((label.to_string(), l1, wall));
    }
    if out.is_empty() {
        return Err(format!("{}: no points", path.display()));
    }
    Ok(out)
}

fn main() -> std::process::ExitCode {
    common::main(|args: &Args| args.threads, run)
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    // Read first: a bad file is refused before the sweep, not after it.
    let pysph: Vec<(String, f64, f64)> = match &args.pysph {
        Some(path) => read_pysph(path)?,
        None => PYSPH
            .iter()
            .map(|&(l, e, t)| (l.to_string(), e, t))
            .collect(),
    };
    let resolutions = &args.nx;
    let kernels: Vec<(KernelKind, f64)> = args
        .kernels
        .iter()
        .map(|k| {
            let (name, h) = k
                .split_once(':')
                .ok_or(format!("`{k}`: expected kernel:h_over_dx"))?;
            let kind = KernelKind::from_name(name).ok_or(format!("unknown kernel `{name}`"))?;
            let h: f64 = h.parse().map_err(|_| format!("`{k}`: bad h/dx"))?;
            Ok((kind, h))
        })
        .collect::<Result<_, String>>()?;
    if resolutions.iter().any(|&n| n < 4) || kernels.is_empty() {
        return Err("need --nx values >= 4 and at least one kernel".into());
    }
    let mut points = Vec::new();
    println!(
        "# Taylor-Green Re = 100, t = {}, {} thread(s)",
        args.t_end,
        rayon::current_num_threads()
    );
    println!(
        "{:>5} {:>16} {:>6} {:>6} {:>8} {:>3} {:>9} {:>9} {:>12}",
        "nx", "kernel", "h/dx", "A", "start", "m4", "L1", "wall_s", "psteps/s"
    );
    for &nx in resolutions {
        for &(kernel, h_over_dx) in &kernels {
            for (start, shifting, fourth_moment, consistent) in [
                ("lattice", 0.0, false, false),
                ("lattice", 12.0, false, false),
                ("packed", 0.0, false, false),
                ("packed", 0.25, false, false),
                ("packed", 0.25, true, false),
                ("packed", 0.25, false, true),
            ] {
                let base = if start == "packed" {
                    TaylorGreen::default()
                } else {
                    TaylorGreen::lattice()
                };
                let scene = TaylorGreen {
                    nx,
                    h_over_dx,
                    kernel,
                    shifting: (shifting > 0.0 && !consistent).then(|| ParticleShifting {
                        coefficient: shifting,
                        ..Default::default()
                    }),
                    consistent: consistent.then(|| ConsistentShifting {
                        coefficient: shifting,
                        ..Default::default()
                    }),
                    fourth_moment,
                    ..base
                };
                let started = Instant::now();
                let mut sim = scene.build(None)?;
                let run = sim.run_until(args.t_end);
                let wall = started.elapsed().as_secs_f64();
                let l1 = match run {
                    Ok(()) => scene.l1_error(&mut sim),
                    Err(e) => {
                        println!(
                            "{nx:>5} {kernel:>16} {h_over_dx:>6} {shifting:>6} {start:>8} stopped: {e}"
                        );
                        continue;
                    }
                };
                let particle_steps = (sim.particle_count() as u64 * sim.clock().step) as f64;
                let m4 = if fourth_moment { "yes" } else { "no" };
                let method = if consistent { " consistent" } else { "" };
                println!(
                    "{nx:>5} {kernel:>16} {h_over_dx:>6} {shifting:>6} {start:>8} {m4:>3} {l1:>9.4} {wall:>9.2} {:>12.3e}{method}",
                    particle_steps / wall
                );
                points.push(Point {
                    label: format!(
                        "nx={nx} {kernel} h/dx={h_over_dx} A={shifting} {start}{}{method}",
                        if fourth_moment { " fourth-moment" } else { "" }
                    ),
                    nx,
                    kernel: kernel.to_string(),
                    h_over_dx,
                    shifting,
                    start,
                    fourth_moment,
                    consistent,
                    l1,
                    wall,
                    particle_steps,
                });
            }
        }
    }
    // Pareto front: no other point is both faster and more accurate.
    let front: Vec<bool> = points
        .iter()
        .map(|p| {
            !points
                .iter()
                .any(|q| q.wall <= p.wall && q.l1 <= p.l1 && (q.wall < p.wall || q.l1 < p.l1))
        })
        .collect();
    write_table(
        &args.out.join("points.parquet"),
        vec![
            Column::F64("nx", points.iter().map(|p| p.nx as f64).collect()),
            Column::Str("kernel", points.iter().map(|p| p.kernel.clone()).collect()),
            Column::F64("h_over_dx", points.iter().map(|p| p.h_over_dx).collect()),
            Column::F64("shifting", points.iter().map(|p| p.shifting).collect()),
            Column::Str(
                "start",
                points.iter().map(|p| p.start.to_string()).collect(),
            ),
            Column::Str(
                "fourth_moment",
                points
                    .iter()
                    .map(|p| if p.fourth_moment { "yes" } else { "no" }.to_string())
                    .collect(),
            ),
            Column::Str(
                "consistent_shifting",
                points
                    .iter()
                    .map(|p| if p.consistent { "yes" } else { "no" }.to_string())
                    .collect(),
            ),
            Column::F64("l1", points.iter().map(|p| p.l1).collect()),
            Column::F64("wall_s", points.iter().map(|p| p.wall).collect()),
            Column::F64(
                "particle_steps",
                points.iter().map(|p| p.particle_steps).collect(),
            ),
            Column::Str(
                "pareto",
                front
                    .iter()
                    .map(|&f| if f { "front" } else { "" }.to_string())
                    .collect(),
            ),
        ],
    )?;
    let png = args.out.join("pareto.png");
    plot(&png, &points, &front, &pysph)?;
    println!(
        "# wrote {} and points.parquet under {}",
        png.display(),
        args.out.display()
    );
    // The fastest run that reaches PySPH edac's nx = 50 accuracy.
    let reference = pysph.iter().find(|p| p.0.contains("edac nx=50"));
    if let Some((label, l1, wall)) = reference {
        let best = points
            .iter()
            .filter(|p| p.l1 <= *l1)
            .min_by(|a, b| a.wall.total_cmp(&b.wall));
        if let Some(b) = best {
            println!(
                "# fastest run with L1 <= {l1}: {} in {:.2} s (speed-up over {label}'s {wall} s: {:.1}x)",
                b.label,
                b.wall,
                wall / b.wall
            );
        }
    }
    for (label, l1, wall) in &pysph {
        println!(
            "RESULT case=pysph label={} measured={} l1={l1:.4} wall_s={wall:.3}",
            label.replace(' ', "_"),
            if args.pysph.is_some() {
                "this_run"
            } else {
                "built_in"
            }
        );
    }
    for (p, f) in points.iter().zip(&front) {
        println!(
            "RESULT case=speed_accuracy nx={} kernel={} h_over_dx={} shifting={} start={} fourth_moment={} consistent_shifting={} threads={} l1={:.4} wall_s={:.3} pareto={f}",
            p.nx,
            p.kernel,
            p.h_over_dx,
            p.shifting,
            p.start,
            p.fourth_moment,
            p.consistent,
            rayon::current_num_threads(),
            p.l1,
            p.wall
        );
    }
    Ok(())
}

fn plot(
    path: &std::path::Path,
    points: &[Point],
    front: &[bool],
    pysph: &[(String, f64, f64)],
) -> Result<(), Box<dyn std::error::Error>> {
    use plotters::prelude::*;
    common::register_font()?;
    let all_t = points
        .iter()
        .map(|p| p.wall)
        .chain(pysph.iter().map(|p| p.2));
    let all_e = points.iter().map(|p| p.l1).chain(pysph.iter().map(|p| p.1));
    let (t0, t1) = all_t.fold((f64::INFINITY, 0.0f64), |(a, b), t| (a.min(t), b.max(t)));
    let (e0, e1) = all_e.fold((f64::INFINITY, 0.0f64), |(a, b), e| (a.min(e), b.max(e)));
    common::png_chart(path, (1000, 700), |root| {
        root.fill(&WHITE)?;
        let mut c = ChartBuilder::on(root)
            .caption(
                "Taylor-Green Re = 100, t = 0.5: L1 error against wall time",
                ("sans-serif", 22),
            )
            .margin(16)
            .x_label_area_size(48)
            .y_label_area_size(80)
            .build_cartesian_2d(
                // Room on the right for the labels of the reference points.
                (t0 * 0.7..t1 * 4.0).log_scale(),
                // Room below for the legend, under the most accurate points.
                (e0 * 0.25..e1 * 1.5).log_scale(),
            )?;
        c.configure_mesh()
            .x_desc("wall time (s)")
            .y_desc("L1 velocity error")
            .label_style(("sans-serif", 15))
            // Three decimals without trailing zeros: log-axis ticks such as 0.3 print as
            // `0.30000000000000004` otherwise.
            .y_label_formatter(&|v| {
                let s = format!("{v:.3}");
                s.trim_end_matches('0').trim_end_matches('.').to_string()
            })
            .draw()?;
        let shifted = RGBColor(200, 40, 40);
        let plain = RGBColor(60, 90, 200);
        let packed = RGBColor(230, 150, 0);
        let packed_shifted = RGBColor(150, 40, 160);
        let corrected = RGBColor(0, 160, 160);
        let consistent = RGBColor(40, 160, 40);
        // One legend entry per configuration, so that the legend fits the chart.
        let group = |p: &Point| match (p.start, p.shifting > 0.0) {
            _ if p.consistent => 0,
            _ if p.fourth_moment => 1,
            ("packed", true) => 2,
            ("packed", false) => 3,
            (_, true) => 4,
            _ => 5,
        };
        let groups = [
            (consistent, "packed + consistent shifting A = 0.25"),
            (corrected, "packed + A = 0.25 + fourth-moment correction"),
            (packed_shifted, "packed + A = 0.25"),
            (packed, "packed"),
            (shifted, "lattice + A = 12"),
            (plain, "lattice"),
        ];
        for (k, &(color, name)) in groups.iter().enumerate() {
            c.draw_series(
                points
                    .iter()
                    .filter(|p| group(p) == k)
                    .map(|p| Circle::new((p.wall, p.l1), 4, color.filled())),
            )?
            .label(format!("ecsph: {name}"))
            .legend(move |(x, y)| Circle::new((x + 10, y), 4, color.filled()));
        }
        let mut pf: Vec<(f64, f64)> = points
            .iter()
            .zip(front)
            .filter(|(_, f)| **f)
            .map(|(p, _)| (p.wall, p.l1))
            .collect();
        pf.sort_by(|a, b| a.0.total_cmp(&b.0));
        c.draw_series(LineSeries::new(pf, BLACK.stroke_width(2)))?
            .label("ecsph Pareto front")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
        let green = RGBColor(20, 140, 40);
        for &(ref name, e, t) in pysph {
            c.draw_series(std::iter::once(TriangleMarker::new(
                (t, e),
                7,
                green.filled(),
            )))?;
            c.draw_series(std::iter::once(Text::new(
                name.to_string(),
                (t * 1.05, e * 1.05),
                ("sans-serif", 14).into_font().color(&green),
            )))?;
        }
        c.configure_series_labels()
            .legend_area_size(30)
            .position(SeriesLabelPosition::LowerLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 14))
            .draw()?;
        Ok(())
    })
}
