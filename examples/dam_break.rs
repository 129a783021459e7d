//! 2D dam break (see `ecsph::validation::dam_break`), two geometries:
//!
//! - `--scene martin-moyce` (default): a column `a` wide and `2a` high in a tank `4a` long,
//!   the surge front against Martin & Moyce (1952), `T = t sqrt(2 g / a)`;
//! - `--scene wall-impact`: the tank of Buchner (2002) / Colagrossi & Landrini (2003) and
//!   Lobovsky et al. (2014), a column `2H` wide and `H = a` high, the far-wall pressure at four
//!   probes against both experiments, `T = t sqrt(g / H)`.
//!
//! Each `--a` (column size) runs at each `--n` (particles per `a`, coarse to fine). Prints one
//! line per output time, `RESULT case=dam_break a=.. n=.. T=.. front=.. p_probe=..`; with three
//! or more resolutions, `RESULT case=dam_break_convergence ..` (the front's differences between
//! resolutions and the observed order); in the wall-impact scene, per probe, `RESULT
//! case=dam_break_impact ..` (the first impact's arrival time, peak and its time, its impulse
//! `int p dT` over 0.1 and 0.3 after the arrival against the experiment's, and the mean
//! pressure after it). Writes the particle tables of the first run, `probes.parquet` (every run,
//! every output time), `pressure.parquet` (every run, every probe, every step) and the charts
//! `front.png` and `pressure_y*.png` into `--out` (default `out/dam_break`).
//!
//! ```text
//! cargo run --release --features studies --example dam_break -- --a 1,0.05715 --n 40
//! cargo run --release --features studies --example dam_break -- --scene wall-impact --a 0.3 --n 40,80,160 --t-max 7 --every 0.1
//! ```

mod common;

use clap::{Parser, ValueEnum};
use common::{Column, Series, chart, write_table};
use ecsph::prelude::*;
use ecsph::validation::dam_break::{
    BUCHNER_2002, DamBreak, Diffusion, LOBOVSKY_2014, MARTIN_MOYCE_1952,
};
use indicatif::{ProgressBar, ProgressStyle};
use std::time::Instant;

#[derive(Clone, Copy, Debug, PartialEq, ValueEnum)]
enum Scene {
    /// Martin & Moyce (1952): column a x 2a, tank 4a, the surge front.
    MartinMoyce,
    /// Buchner (2002) / Lobovsky et al. (2014): column 2H x H, tank 5.366 H, wall pressure.
    WallImpact,
}

#[derive(Parser, Debug)]
struct Args {
    /// The geometry.
    #[arg(long, value_enum, default_value = "martin-moyce")]
    scene: Scene,
    /// Length units a (m): the column width (martin-moyce) or height (wall-impact); one run
    /// each.
    #[arg(long, value_delimiter = ',', default_value = "1,0.05715")]
    a: Vec<f64>,
    /// Particles per a, one run each (coarse to fine).
    #[arg(long, value_delimiter = ',', default_value = "40")]
    n: Vec<usize>,
    /// Density diffusion: `antuono` (Antuono et al. 2010, renormalised gradient) or
    /// `molteni` (Molteni & Colagrossi 2009).
    #[arg(long, default_value = "antuono")]
    diffusion: String,
    /// Last output time T (martin-moyce: the front reaches the right wall near T = 3; later
    /// times show the impact on the wall probe).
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
    /// Sound speed over the largest free-fall speed (the scene's default: 10). A larger
    /// value shortens the model's acoustic ringing of an impact; the step, and so the cost,
    /// shrinks as its inverse.
    #[arg(long)]
    mach_factor: Option<f64>,
    /// Artificial-viscosity coefficient alpha (`nu = alpha h c0 / 8`; the scene's default:
    /// 0.02). To keep `nu` when raising `--mach-factor`, lower alpha in proportion.
    #[arg(long)]
    alpha: Option<f64>,
}

fn main() -> std::process::ExitCode {
    common::exit(run())
}

/// One probe's record of one run: `(T, p / (rho0 g a))` after every step.
struct Trace {
    a: f64,
    n: usize,
    y: f64,
    points: Vec<(f64, f64)>,
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    common::init_logging();
    let args = Args::parse();
    if args.a.is_empty() || args.a.iter().any(|a| !(*a > 0.0)) {
        return Err("need positive --a values".into());
    }
    if args.n.is_empty() || args.n.iter().any(|&n| n < 4) {
        return Err("need --n values >= 4".into());
    }
    if !(args.t_max > 0.0 && args.every > 0.0) {
        return Err("need --t-max > 0 and --every > 0".into());
    }
    let diffusion = match args.diffusion.as_str() {
        "antuono" => Diffusion::Antuono2010,
        "molteni" => Diffusion::MolteniColagrossi2009,
        other => return Err(format!("unknown diffusion `{other}` (antuono, molteni)").into()),
    };
    let rows = (args.t_max / args.every).round() as usize;
    let (mut ca, mut cn, mut ct, mut cf, mut cp) = (vec![], vec![], vec![], vec![], vec![]);
    let mut series = Vec::new();
    let mut lines = Vec::new();
    let mut traces: Vec<Trace> = Vec::new();
    // front[a index][n index] = front at each output time
    let mut fronts: Vec<Vec<Vec<f64>>> = vec![vec![]; args.a.len()];
    let mut k = 0;
    for (ia, &a) in args.a.iter().enumerate() {
        for &n in &args.n {
            let mut scene = DamBreak {
                diffusion,
                ..match args.scene {
                    Scene::MartinMoyce => DamBreak {
                        a,
                        n,
                        ..Default::default()
                    },
                    Scene::WallImpact => DamBreak::wall_impact(a, n),
                }
            };
            if let Some(m) = args.mach_factor {
                scene.mach_factor = m;
            }
            if let Some(alpha) = args.alpha {
                scene.alpha = alpha;
            }
            let output = (k == 0).then(|| {
                let o = OutputConfig::new(&args.out)
                    .every_time(scene.time_of(args.every))
                    .on_existing(OnExisting::Overwrite);
                if args.vtk { o.vtk(VtkFormat::Zlib) } else { o }
            });
            k += 1;
            let mut sim = scene.build(output)?;
            // Ctrl-C / SIGTERM: the step completes, the output is finished, the error names the
            // snapshot to restart from.
            sim.world_mut().insert_resource(StopRequest::on_signals()?);
            println!(
                "# dam break a = {a} m, n = {n}: {} fluid particles, dx = {:.4e} m, c0 = {:.3} m/s",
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
            let mut run_traces: Vec<Trace> = scene
                .probes
                .iter()
                .zip(scene.pressures(&mut sim)?)
                .map(|(&y, p)| Trace {
                    a,
                    n,
                    y,
                    points: vec![(0.0, p)],
                })
                .collect();
            let unit = scene.time_of(1.0);
            for row in 0..=rows {
                let big_t = args.every * row as f64;
                // Step to the output time (the last step shortened to land on it), sampling
                // the wall probes after every step: an impact lasts a few hundred steps.
                let end = scene.time_of(big_t);
                loop {
                    let clock = sim.clock();
                    let left = end - clock.time;
                    if row == 0 || left <= 1e-12 * end.max(clock.dt) {
                        break;
                    }
                    if clock.dt > left {
                        sim.world_mut().resource_mut::<Clock>().dt = left;
                    }
                    sim.step()?;
                    let t = sim.clock().time / unit;
                    for (tr, p) in run_traces.iter_mut().zip(scene.pressures(&mut sim)?) {
                        tr.points.push((t, p));
                    }
                }
                let (f, p) = (scene.front(&mut sim)?, scene.probe(&mut sim)?);
                progress.set_position(row as u64);
                progress.set_message(format!("{big_t:.2}"));
                println!("{big_t:>8.3} {f:>10.4} {p:>10.4} {:>8}", sim.clock().step);
                ca.push(a);
                cn.push(n as f64);
                ct.push(big_t);
                cf.push(f);
                cp.push(p);
                front.push((big_t, f));
                lines.push(format!(
                    "RESULT case=dam_break scene={:?} a={a} n={n} T={big_t:.3} front={f:.4} \
                     p_probe={p:.4}",
                    args.scene
                ));
            }
            progress.finish_and_clear();
            let count = sim.particle_count();
            let steps = sim.clock().step;
            let wall = started.elapsed().as_secs_f64();
            sim.finish()?;
            let (inside, corrected, deepest) = scene.wall_corrections(&sim);
            println!(
                "# a = {a}, n = {n}: {steps} steps in {wall:.1} s, {:.3e} particle-steps/s; \
                 {inside} fluid particles found inside walls over the run, {corrected} put back \
                 on the surface (deepest {:.2e} dx)",
                count as f64 * steps as f64 / wall,
                deepest / scene.dx()
            );
            lines.push(format!(
                "RESULT case=dam_break_walls a={a} n={n} T_max={} steps={steps} inside={inside} \
                 corrected={corrected} depth_max_over_dx={:.3e} wall_s={wall:.1}",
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
                "RESULT case=dam_break_energy a={a} n={n} T_max={} released={:.4e} \
                 kinetic={:.4e} wall_work={:.4e} balance={:.4e}",
                args.t_max,
                first.potential - d.potential,
                d.kinetic,
                d.wall_work,
                (d.total - d.wall_work) - (first.total - first.wall_work)
            ));
            if args.scene == Scene::WallImpact {
                for tr in &run_traces {
                    lines.push(impact_line(tr));
                }
            }
            fronts[ia].push(front.iter().map(|p| p.1).collect());
            series.push(Series::line(format!("ecsph, a = {a} m, n = {n}"), front, k));
            traces.extend(run_traces);
        }
    }
    // Convergence of the front: differences between successive resolutions at each output
    // time, and the observed order from the three finest (equal refinement ratios assumed).
    if args.n.len() >= 3 {
        let m = args.n.len();
        let ratio = args.n[m - 1] as f64 / args.n[m - 2] as f64;
        for (ia, &a) in args.a.iter().enumerate() {
            let f = &fronts[ia];
            let rows_of = |k: usize| f[k].iter().skip(1);
            for (row, ((&c, &mid), &fine)) in rows_of(m - 3)
                .zip(rows_of(m - 2))
                .zip(rows_of(m - 1))
                .enumerate()
            {
                let big_t = args.every * (row + 1) as f64;
                let (d1, d2) = ((c - mid).abs(), (mid - fine).abs());
                let order = if d2 > 0.0 && d1 > 0.0 {
                    (d1 / d2).ln() / ratio.ln()
                } else {
                    f64::NAN
                };
                lines.push(format!(
                    "RESULT case=dam_break_convergence a={a} n={},{},{} T={big_t:.3} \
                     front={c:.4},{mid:.4},{fine:.4} diff_coarse={d1:.3e} diff_fine={d2:.3e} \
                     order={order:.2}",
                    args.n[m - 3],
                    args.n[m - 2],
                    args.n[m - 1]
                ));
            }
        }
    }
    let time_label = match args.scene {
        Scene::MartinMoyce => "T = t sqrt(2 g / a)",
        Scene::WallImpact => "T = t sqrt(g / H)",
    };
    if args.scene == Scene::MartinMoyce {
        series.push(Series::points(
            "Martin & Moyce 1952 (n^2 = 2, a = 2.25 in)",
            MARTIN_MOYCE_1952.to_vec(),
            0,
        ));
    }
    write_table(
        &args.out.join("probes.parquet"),
        vec![
            Column::F64("a", ca),
            Column::F64("n", cn),
            Column::F64("T", ct),
            Column::F64("front_over_a", cf),
            Column::F64("p_probe_over_rho_g_a", cp),
        ],
    )?;
    let (mut pa, mut pn, mut py, mut pt, mut pp) = (vec![], vec![], vec![], vec![], vec![]);
    for tr in &traces {
        for &(t, p) in &tr.points {
            pa.push(tr.a);
            pn.push(tr.n as f64);
            py.push(tr.y);
            pt.push(t);
            pp.push(p);
        }
    }
    write_table(
        &args.out.join("pressure.parquet"),
        vec![
            Column::F64("a", pa),
            Column::F64("n", pn),
            Column::F64("y_over_a", py),
            Column::F64("T", pt),
            Column::F64("p_over_rho_g_a", pp),
        ],
    )?;
    let png = args.out.join("front.png");
    chart(
        &png,
        &format!("dam break surge front, n = {:?} per a", args.n),
        time_label,
        "front / a",
        &series,
    )?;
    if args.scene == Scene::WallImpact {
        let mut heights: Vec<f64> = traces.iter().map(|t| t.y).collect();
        heights.dedup();
        heights.sort_by(f64::total_cmp);
        heights.dedup();
        for y in heights {
            let mut s: Vec<Series> = traces
                .iter()
                .filter(|t| t.y == y)
                .enumerate()
                .map(|(i, t)| {
                    let label = format!(
                        "ecsph, a = {} m, n = {}, averaged over {SMOOTHING} T",
                        t.a, t.n
                    );
                    Series::line(label, smoothed(&t.points, SMOOTHING), i + 1)
                })
                .collect();
            if let Some((_, data)) = LOBOVSKY_2014.iter().find(|(h, _)| (*h - y).abs() < 1e-9) {
                s.push(Series::points(
                    format!("Lobovsky et al. 2014, {:.0} mm of H = 0.3 m", y * 300.0),
                    data.to_vec(),
                    0,
                ));
            }
            if (y - 0.2).abs() < 1e-9 {
                s.push(Series::points("Buchner 2002", BUCHNER_2002.to_vec(), 0));
            }
            chart(
                &args.out.join(format!("pressure_y{y}.png")),
                &format!("far-wall pressure at y = {y} H"),
                time_label,
                "p / (rho g H)",
                &s,
            )?;
        }
    }
    println!(
        "# wrote {} and probes.parquet, pressure.parquet under {}",
        png.display(),
        args.out.display()
    );
    for l in lines {
        println!("{l}");
    }
    Ok(())
}

/// The window of the smoothed probe signal, in `T`: the acoustic ringing of a weakly
/// compressible impact has periods of a few `dx / c0`; pressure sensors and their sampling
/// average over milliseconds (0.02 T is 3.5 ms at H = 0.3 m).
const SMOOTHING: f64 = 0.02;

/// `points` (increasing in `T`) averaged over the window `[T - w/2, T + w/2]`.
fn smoothed(points: &[(f64, f64)], w: f64) -> Vec<(f64, f64)> {
    let (mut lo, mut hi, mut sum) = (0, 0, 0.0);
    points
        .iter()
        .map(|&(t, _)| {
            while hi < points.len() && points[hi].0 <= t + 0.5 * w {
                sum += points[hi].1;
                hi += 1;
            }
            while points[lo].0 < t - 0.5 * w {
                sum -= points[lo].1;
                lo += 1;
            }
            (t, sum / (hi - lo) as f64)
        })
        .collect()
}

/// The first impact at one probe: the arrival (the first time the pressure passes
/// `0.1 rho0 g a`), the peak within `0.5` after it (raw, and of the signal smoothed over
/// [`SMOOTHING`]), and the mean over `[T + 0.5, T + 1.5]` (the quasi-steady load of the
/// run-up).
fn impact_line(tr: &Trace) -> String {
    let arrival = tr.points.iter().find(|p| p.1 > 0.1).map(|p| p.0);
    let peak =
        |pts: &[(f64, f64)], t0: f64| {
            pts.iter().filter(|p| p.0 >= t0 && p.0 <= t0 + 0.5).fold(
                (t0, f64::NEG_INFINITY),
                |b, p| if p.1 > b.1 { *p } else { b },
            )
        };
    let (raw, smooth, mean) = match arrival {
        Some(t0) => {
            let later: Vec<f64> = tr
                .points
                .iter()
                .filter(|p| p.0 >= t0 + 0.5 && p.0 <= t0 + 1.5)
                .map(|p| p.1)
                .collect();
            let mean = mean_of(&later);
            let s = smoothed(&tr.points, SMOOTHING);
            (peak(&tr.points, t0), peak(&s, t0), mean)
        }
        None => ((f64::NAN, f64::NAN), (f64::NAN, f64::NAN), f64::NAN),
    };
    // The load on a fixed window, against the experiment's digitised points on the same window.
    let window = |pts: &[(f64, f64)]| {
        let inside: Vec<f64> = pts
            .iter()
            .filter(|p| p.0 >= WINDOW.0 && p.0 <= WINDOW.1)
            .map(|p| p.1)
            .collect();
        mean_of(&inside)
    };
    let data = LOBOVSKY_2014
        .iter()
        .find(|(h, _)| (*h - tr.y).abs() < 1e-9)
        .map(|(_, d)| *d)
        .or(((tr.y - 0.2).abs() < 1e-9).then_some(&BUCHNER_2002[..]));
    let experiment = data.map_or(f64::NAN, trapezoid_mean);
    // The impulse of the first impact over each window after the arrival, the model's and
    // the experiment's, each from its first point above `0.1 rho0 g a` (the same rule as the
    // model's arrival: interpolating across the digitised points' gap before the rise would
    // move the experiment's start by 0.02, its 0.1-window impulse by 15%).
    let impulses = |pts: &[(f64, f64)], t0: Option<f64>| {
        IMPULSE.map(|w| t0.map_or(f64::NAN, |t0| integral(pts, t0, t0 + w)))
    };
    let model_impulse = impulses(&tr.points, arrival);
    let experiment_impulse = data.map_or([f64::NAN; 2], |d| {
        let mut pts = d.to_vec();
        pts.sort_by(|x, y| x.0.total_cmp(&y.0));
        let t0 = pts.iter().find(|p| p.1 > 0.1).map(|p| p.0);
        impulses(&pts, t0)
    });
    format!(
        "RESULT case=dam_break_impact a={} n={} y_over_a={} T_arrival={:.3} T_peak={:.3} \
         p_peak={:.3} T_peak_smoothed={:.3} p_peak_smoothed={:.3} p_mean_after={mean:.3} \
         p_mean_3_4={:.3} experiment_mean_3_4={experiment:.3} impulse_0_1={:.4} \
         impulse_0_3={:.4} experiment_impulse_0_1={:.4} experiment_impulse_0_3={:.4}",
        tr.a,
        tr.n,
        tr.y,
        arrival.unwrap_or(f64::NAN),
        raw.0,
        raw.1,
        smooth.0,
        smooth.1,
        window(&tr.points),
        model_impulse[0],
        model_impulse[1],
        experiment_impulse[0],
        experiment_impulse[1],
    )
}

/// The mean of `values`; NaN when there are none (a run that ends before the window).
fn mean_of(values: &[f64]) -> f64 {
    if values.is_empty() {
        f64::NAN
    } else {
        values.iter().sum::<f64>() / values.len() as f64
    }
}

/// The fixed window of the mean load, in `T`: after the first impact's peak at every probe
/// and before the plunging wave returns (T ~ 5.5).
const WINDOW: (f64, f64) = (3.0, 4.0);

/// The mean over [`WINDOW`] of digitised `(T, p)` points: the trapezoid rule on the points
/// inside, linearly interpolated to the window's ends.
fn trapezoid_mean(points: &[(f64, f64)]) -> f64 {
    integral(points, WINDOW.0, WINDOW.1) / (WINDOW.1 - WINDOW.0)
}

/// `int_a^b p dT` of `(T, p)` points by the trapezoid rule, linearly interpolated to `a` and
/// `b` (NaN when the points do not reach `b`).
fn integral(points: &[(f64, f64)], a: f64, b: f64) -> f64 {
    let mut pts: Vec<(f64, f64)> = points.to_vec();
    pts.sort_by(|x, y| x.0.total_cmp(&y.0));
    if pts.len() < 2 || pts[pts.len() - 1].0 < b {
        return f64::NAN;
    }
    let at = |t: f64| {
        let k = pts.partition_point(|p| p.0 < t).clamp(1, pts.len() - 1);
        let ((t0, p0), (t1, p1)) = (pts[k - 1], pts[k]);
        if t1 > t0 {
            p0 + (p1 - p0) * (t - t0) / (t1 - t0)
        } else {
            p1
        }
    };
    let mut curve = vec![(a, at(a))];
    curve.extend(pts.iter().filter(|p| p.0 > a && p.0 < b));
    curve.push((b, at(b)));
    curve
        .windows(2)
        .map(|w| 0.5 * (w[0].1 + w[1].1) * (w[1].0 - w[0].0))
        .sum()
}

/// The impulse windows after the arrival, in `T`: the first impact's spike (0.1 T is 17 ms
/// at H = 0.3 m) and the run-up that follows. The impulse `int p dT` of an impact does not
/// depend on the model's sound speed, which its peak does (VALIDATION.md).
const IMPULSE: [f64; 2] = [0.1, 0.3];
