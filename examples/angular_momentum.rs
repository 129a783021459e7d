//! Angular momentum of a free rotating disc (2D) and ball (3D) under each dissipation model.
//!
//! MCG pair forces are central (II.24-II.25), so `L` is conserved to round-off; Morris
//! (II.46) and the general form with `lambda != mu` (III.55) exert pair forces along `u_ij`
//! and lose angular momentum where the rigid rotation meets the free surface.
//!
//! ```text
//! cargo run --release --features studies --example angular_momentum
//! ```
//! Writes `out/angular_momentum/history.parquet` (L(t)/L(0) per model) and
//! `out/angular_momentum/angular_momentum.png`.

mod common;

use common::{Column, write_table};

use clap::Parser;
use ecsph::dim::Dim;
use ecsph::prelude::*;
use ecsph::testing::{SplitMix64, hex_lattice, lattice};

#[derive(Parser, Debug)]
struct Args {
    /// Particle spacing of the disc (m); the ball uses 2.5x this.
    #[arg(long, default_value_t = 0.025)]
    dx: f64,
    /// Simulated time (s); the rotation period is 2 pi s.
    #[arg(long, default_value_t = 1.0)]
    t_end: f64,
    /// Kinematic viscosity (m^2/s); rho = 1.
    #[arg(long, default_value_t = 5e-3)]
    nu: f64,
    /// Output directory.
    #[arg(long, default_value = "out/angular_momentum")]
    out: std::path::PathBuf,
}

struct Series {
    dim: usize,
    model: String,
    /// `model=..` value of the RESULT line (with `lambda_over_mu=..` for the general form).
    key: String,
    t: Vec<f64>,
    l: Vec<f64>,
    /// Largest rise of the total energy over the initial kinetic energy (0 when it only falls).
    rise: f64,
}

fn models(mu: f64) -> Vec<(PaperDissipation, String, String)> {
    vec![
        (
            PaperDissipation::MonaghanClearyGingold,
            "mcg".into(),
            "mcg".into(),
        ),
        (PaperDissipation::Morris, "morris".into(), "morris".into()),
        (
            PaperDissipation::Newtonian { lambda: 0.0 },
            "newtonian lambda=0".into(),
            "newtonian lambda_over_mu=0".into(),
        ),
        (
            PaperDissipation::Newtonian { lambda: 2.0 * mu },
            "newtonian lambda=2mu".into(),
            "newtonian lambda_over_mu=2".into(),
        ),
    ]
}

/// Runs a free body of radius 0.5 m in rigid rotation (axis `axis`, 1 rad/s) plus 2% noise.
fn run<D: Dim>(
    points: Vec<D::Vector>,
    dx: f64,
    model: PaperDissipation,
    mu: f64,
    t_end: f64,
    axis: glam::DVec3,
) -> SphResult<(Vec<f64>, Vec<f64>, f64)> {
    let mut sim = Simulation::<D>::builder()
        .kernel(KernelKind::WendlandC2, 1.5 * dx)
        .eos(WeaklyCompressible::linear(1.0, 10.0))
        .paper_dissipation(model, mu)
        // The energy check would stop lambda > mu, whose III.55 dissipation is not positive
        // definite: here its energy change is reported instead.
        .stability(StabilityChecks {
            energy_rise: None,
            ..Default::default()
        })
        .build()?;
    sim.spawn_fluid(&points, dx, |_| D::Vector::ZERO);
    sim.calibrate_masses(1.0)?;
    let mut rng = SplitMix64::new(1);
    let world = sim.world_mut();
    for (r, mut u) in world
        .query::<(&Position<D>, &mut Velocity<D>)>()
        .iter_mut(world)
    {
        let v = axis.cross(r.0.to_3d());
        let mut w = D::Vector::ZERO;
        for k in 0..D::N {
            w.set(k, v[k]);
        }
        u.0 = w + rng.vector::<D::Vector>() * 0.02;
    }
    sim.initialize()?;
    let l0 = sim.diagnostics().angular_momentum;
    let (e0, k0) = (sim.diagnostics().total, sim.diagnostics().kinetic);
    let mut rise: f64 = 0.0;
    let (mut t, mut l) = (vec![0.0], vec![1.0]);
    for s in 1..=50 {
        sim.run_until(t_end * s as f64 / 50.0)?;
        let d = sim.diagnostics();
        t.push(d.time);
        l.push(d.angular_momentum.dot(l0) / l0.length_squared());
        rise = rise.max((d.total - e0) / k0);
    }
    Ok((t, l, rise))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    common::init_logging();
    let args = Args::parse();
    std::fs::create_dir_all(&args.out)?;
    let mu = args.nu;
    let mut all = Vec::new();
    let disc: Vec<DVec2> = {
        let nx = (1.2 / args.dx) as usize;
        let ny = (1.2 / (args.dx * 3f64.sqrt() / 2.0)) as usize / 2 * 2;
        hex_lattice(nx, ny, args.dx)
            .into_iter()
            .map(|p| p - DVec2::splat(0.6))
            .filter(|p| p.length() < 0.5)
            .collect()
    };
    let dx3 = 2.5 * args.dx;
    let n3 = (1.0 / dx3).round() as usize;
    let ball: Vec<DVec3> = lattice::<D3>([n3, n3, n3], dx3)
        .into_iter()
        .map(|p| p - DVec3::splat(0.5 * n3 as f64 * dx3))
        .filter(|p| p.length() < 0.5)
        .collect();
    println!(
        "# disc: {} particles (dx = {}), ball: {} particles (dx = {dx3}), nu = {}, t_end = {}",
        disc.len(),
        args.dx,
        ball.len(),
        args.nu,
        args.t_end
    );
    for (model, name, key) in models(mu) {
        let (t, l, rise) = run::<D2>(disc.clone(), args.dx, model, mu, args.t_end, DVec3::Z)?;
        all.push(Series {
            dim: 2,
            model: name.clone(),
            key: key.clone(),
            t,
            l,
            rise,
        });
        let (t, l, rise) = run::<D3>(
            ball.clone(),
            dx3,
            model,
            mu,
            args.t_end,
            DVec3::new(0.2, -0.3, 1.0).normalize(),
        )?;
        all.push(Series {
            dim: 3,
            model: name,
            key,
            t,
            l,
            rise,
        });
    }
    for s in &all {
        println!(
            "{}D {:<22} L(t_end)/L(0) - 1 = {:+.3e}; max total-energy rise / E_k(0) = {:.3e}",
            s.dim,
            s.model,
            s.l.last().unwrap() - 1.0,
            s.rise
        );
    }
    write(&args.out.join("history.parquet"), &all)?;
    plot(&args.out.join("angular_momentum.png"), &all, args.t_end)?;
    println!(
        "# wrote {}/history.parquet and angular_momentum.png",
        args.out.display()
    );
    for s in &all {
        let drift = s.l.iter().map(|x| (x - 1.0).abs()).fold(0.0, f64::max);
        println!(
            "RESULT case=angular_momentum dim={} model={} t_end={} max_rel_drift={drift:.3e} energy_rise={:.3e}",
            s.dim, s.key, args.t_end, s.rise
        );
    }
    Ok(())
}

fn write(path: &std::path::Path, all: &[Series]) -> Result<(), Box<dyn std::error::Error>> {
    let rows = || {
        all.iter()
            .flat_map(|s| s.t.iter().zip(&s.l).map(move |(t, l)| (s, *t, *l)))
    };
    write_table(
        path,
        vec![
            Column::U64("dim", rows().map(|r| r.0.dim as u64).collect()),
            Column::Str("model", rows().map(|r| r.0.model.clone()).collect()),
            Column::F64("time", rows().map(|r| r.1).collect()),
            Column::F64("l_over_l0", rows().map(|r| r.2).collect()),
        ],
    )
}

fn plot(
    path: &std::path::Path,
    all: &[Series],
    t_end: f64,
) -> Result<(), Box<dyn std::error::Error>> {
    use plotters::prelude::*;
    common::register_font()?;
    common::png_chart(path, (1200, 500), |root| {
        root.fill(&WHITE)?;
        let panels = root.split_evenly((1, 2));
        let colors = [BLACK, RED, BLUE, GREEN];
        for (panel, dim) in panels.iter().zip([2usize, 3]) {
            let series: Vec<&Series> = all.iter().filter(|s| s.dim == dim).collect();
            let lo = series
                .iter()
                .flat_map(|s| s.l.iter().cloned())
                .fold(1.0, f64::min);
            let hi = series
                .iter()
                .flat_map(|s| s.l.iter().cloned())
                .fold(1.0, f64::max);
            let pad = 0.05 * (hi - lo).max(1e-3);
            let mut chart = ChartBuilder::on(panel)
                .caption(
                    format!(
                        "{}: L(t) / L(0)",
                        if dim == 2 {
                            "2D free disc"
                        } else {
                            "3D free ball"
                        }
                    ),
                    ("sans-serif", 22),
                )
                .margin(14)
                .x_label_area_size(44)
                .y_label_area_size(70)
                .build_cartesian_2d(0.0..t_end, (lo - pad)..(hi + pad))?;
            chart
                .configure_mesh()
                .x_desc("t (s)")
                .label_style(("sans-serif", 15))
                .draw()?;
            for (s, c) in series.iter().zip(colors) {
                chart
                    .draw_series(LineSeries::new(
                        s.t.iter().cloned().zip(s.l.iter().cloned()),
                        c.stroke_width(2),
                    ))?
                    .label(s.model.clone())
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                    });
            }
            chart
                .configure_series_labels()
                .legend_area_size(30)
                .position(SeriesLabelPosition::LowerLeft)
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font(("sans-serif", 15))
                .draw()?;
        }
        Ok(())
    })
}
