//! The bulk viscosity each dissipation model carries, measured two ways (paper II.39-II.42,
//! III.55; method in `ecsph::validation::bulk_viscosity`).
//!
//! ```text
//! cargo run --release --features studies --example bulk_viscosity            # full table, ~8 min on 2 cores
//! cargo run --release --features studies --example bulk_viscosity -- --quick # reference resolution only
//! ```
//! Writes `out/bulk_viscosity/points.parquet` (every measurement) and
//! `out/bulk_viscosity/kappa_vs_h.png` (static kappa/mu of MCG against h/dx, along a lattice
//! axis and direction-averaged, with the theory), and ends with one `RESULT` line per
//! measurement.

mod common;

use common::{Column, write_table};

use clap::Parser;
use ecsph::dim::Dim;
use ecsph::prelude::*;
use ecsph::validation::bulk_viscosity::*;

#[derive(Parser, Debug)]
struct Args {
    /// Only the reference resolution (no convergence sweep).
    #[arg(long)]
    quick: bool,
    /// Only the 3D static MCG convergence study (direction-averaged), at these lattice sizes
    /// (e.g. `16,24,32,48,64`), with the Richardson extrapolation in n (error ~ n^-2) of the
    /// last two per h/dx; writes `static_3d.parquet`.
    #[arg(long, value_delimiter = ',')]
    static_3d: Option<Vec<usize>>,
    /// Only the 3D dynamic MCG measurement (decaying waves, h/dx 1.3, c0 = 2) at these lattice
    /// sizes (e.g. `24,32`), with the Richardson extrapolation in n (error ~ n^-2) of the last
    /// two; writes `dynamic_3d.parquet`.
    #[arg(long, value_delimiter = ',')]
    dynamic_3d: Option<Vec<usize>>,
    /// Output directory.
    #[arg(long, default_value = "out/bulk_viscosity")]
    out: std::path::PathBuf,
}

const MU: f64 = 2e-3;

#[derive(Clone, Debug)]
struct Point {
    dim: usize,
    model: PaperDissipation,
    method: &'static str,
    direction: &'static str,
    n: usize,
    h_over_dx: f64,
    kappa_over_mu: f64,
    expected: f64,
    /// Measured transverse coefficient over mu: the effective shear viscosity.
    mu_eff_over_mu: f64,
}

fn model_fields(model: PaperDissipation) -> (String, String) {
    match model {
        PaperDissipation::Newtonian { lambda } => (
            "newtonian".into(),
            format!(" lambda_over_mu={}", lambda / MU),
        ),
        m => (m.name().into(), String::new()),
    }
}

fn models() -> Vec<PaperDissipation> {
    paper_models(MU).to_vec()
}

fn static_point<D: Dim>(model: PaperDissipation, n: usize, h_over_dx: f64, along_x: bool) -> Point {
    let s = WaveSetup {
        n,
        h_over_dx,
        kernel: KernelKind::WendlandC2,
        model,
        mu: MU,
        fourth_moment: false,
    };
    let (al, at) = if along_x {
        (
            static_coefficient::<D>(&s, [1, 0, 0], Polarization::Longitudinal),
            static_coefficient::<D>(&s, [1, 0, 0], Polarization::Transverse),
        )
    } else {
        static_coefficients::<D>(&s)
    };
    Point {
        dim: D::N,
        model,
        method: "static",
        direction: if along_x { "x" } else { "averaged" },
        n,
        h_over_dx,
        kappa_over_mu: kappa_over_mu::<D>(al, at),
        expected: expected_kappa_over_mu::<D>(model, MU),
        mu_eff_over_mu: at / MU,
    }
}

fn dynamic_point<D: Dim>(
    model: PaperDissipation,
    n: usize,
    h_over_dx: f64,
    c0: f64,
) -> SphResult<Point> {
    let d = DynamicSetup {
        wave: WaveSetup {
            n,
            h_over_dx,
            kernel: KernelKind::WendlandC2,
            model,
            mu: MU,
            fourth_moment: false,
        },
        c0,
        amplitude: 1e-3 * c0,
        decay_times: 0.3,
    };
    let (al, at) = dynamic_coefficients::<D>(&d)?;
    Ok(Point {
        dim: D::N,
        model,
        method: "dynamic",
        direction: "averaged",
        n,
        h_over_dx,
        kappa_over_mu: kappa_over_mu::<D>(al, at),
        expected: expected_kappa_over_mu::<D>(model, MU),
        mu_eff_over_mu: at / MU,
    })
}

/// Prints one 3D point after `label`: kappa/mu against the theory, mu_eff/mu and the time
/// it took since `started`.
fn report(label: &str, p: &Point, started: std::time::Instant) {
    println!(
        "{label} kappa/mu = {:.4} (theory {:.4}, error {:+.2}%), mu_eff/mu {:.4}, {:.1} s",
        p.kappa_over_mu,
        p.expected,
        100.0 * (p.kappa_over_mu / p.expected - 1.0),
        p.mu_eff_over_mu,
        started.elapsed().as_secs_f64()
    );
}

/// The 3D dynamic MCG kappa/mu (and mu_eff/mu) over `ns`, extrapolated in n.
fn dynamic_3d(ns: &[usize], out: &std::path::Path) -> Result<(), Box<dyn std::error::Error>> {
    if ns.len() < 2 || ns.iter().any(|&n| n < 8) || ns.windows(2).any(|w| w[1] <= w[0]) {
        return Err("--dynamic-3d needs at least two increasing sizes >= 8".into());
    }
    let mcg = PaperDissipation::MonaghanClearyGingold;
    let mut points = Vec::new();
    for &n in ns {
        let started = std::time::Instant::now();
        let p = dynamic_point::<D3>(mcg, n, 1.3, 2.0)?;
        report(&format!("3D dynamic MCG h/dx=1.3 n={n:<3}"), &p, started);
        points.push(p);
    }
    let (p1, p2) = (&points[points.len() - 2], &points[points.len() - 1]);
    let r = (p2.n as f64 / p1.n as f64).powi(2);
    let extrapolate = |a: f64, b: f64| b + (b - a) / (r - 1.0);
    let kappa = extrapolate(p1.kappa_over_mu, p2.kappa_over_mu);
    let mu = extrapolate(p1.mu_eff_over_mu, p2.mu_eff_over_mu);
    write_points(&out.join("dynamic_3d.parquet"), &points)?;
    for p in &points {
        println!(
            "RESULT case=kappa_dynamic_3d h_over_dx=1.3 n={} kappa_over_mu={:.4} mu_eff_over_mu={:.4} theory={:.4}",
            p.n, p.kappa_over_mu, p.mu_eff_over_mu, p.expected
        );
    }
    println!(
        "RESULT case=kappa_dynamic_3d_extrapolated h_over_dx=1.3 n={},{} kappa_over_mu={kappa:.4} mu_eff_over_mu={mu:.4} theory={:.4}",
        p1.n, p2.n, p2.expected
    );
    Ok(())
}

/// The 3D static MCG kappa/mu, direction-averaged, over `ns` per h/dx, extrapolated in n.
fn static_3d(ns: &[usize], out: &std::path::Path) -> Result<(), Box<dyn std::error::Error>> {
    if ns.len() < 2 || ns.iter().any(|&n| n < 8) || ns.windows(2).any(|w| w[1] <= w[0]) {
        return Err("--static-3d needs at least two increasing sizes >= 8".into());
    }
    let mcg = PaperDissipation::MonaghanClearyGingold;
    let mut points = Vec::new();
    let mut results = Vec::new();
    for h in [1.3, 1.5, 2.0, 3.0] {
        let mut row = Vec::new();
        for &n in ns {
            let started = std::time::Instant::now();
            let p = static_point::<D3>(mcg, n, h, false);
            report(&format!("3D static MCG h/dx={h:<4} n={n:<3}"), &p, started);
            row.push((n, p.kappa_over_mu));
            points.push(p);
        }
        let ((n1, k1), (n2, k2)) = (row[row.len() - 2], row[row.len() - 1]);
        let r = (n2 as f64 / n1 as f64).powi(2);
        let extrapolated = k2 + (k2 - k1) / (r - 1.0);
        let expected = expected_kappa_over_mu::<D3>(mcg, MU);
        println!(
            "3D static MCG h/dx={h:<4} extrapolated from n = {n1}, {n2}: kappa/mu = {extrapolated:.4} (error {:+.2}%)",
            100.0 * (extrapolated / expected - 1.0)
        );
        results.push(format!(
            "RESULT case=kappa_static_3d h_over_dx={h} n={n2} kappa_over_mu={k2:.4} extrapolated={extrapolated:.4} theory={expected:.4}"
        ));
    }
    write_points(&out.join("static_3d.parquet"), &points)?;
    for r in results {
        println!("{r}");
    }
    Ok(())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    common::init_logging();
    let args = Args::parse();
    std::fs::create_dir_all(&args.out)?;
    if let Some(ns) = &args.static_3d {
        return static_3d(ns, &args.out);
    }
    if let Some(ns) = &args.dynamic_3d {
        return dynamic_3d(ns, &args.out);
    }
    let mut points = Vec::new();
    let print = |p: &Point| {
        println!(
            "{}D {:<28} {:<8} {:<9} n={:<3} h/dx={:<4} kappa/mu = {:>8.4}   theory {:>7.4}   error {:+.4}   mu_eff/mu {:.4}",
            p.dim,
            format!("{:?}", p.model),
            p.method,
            p.direction,
            p.n,
            p.h_over_dx,
            p.kappa_over_mu,
            p.expected,
            p.kappa_over_mu - p.expected,
            p.mu_eff_over_mu
        )
    };
    // Every model at the reference resolution, both methods.
    for model in models() {
        for p in [
            static_point::<D2>(model, 40, 1.5, false),
            static_point::<D3>(model, 32, 1.5, false),
        ] {
            print(&p);
            points.push(p);
        }
        let p = dynamic_point::<D2>(model, 30, 1.5, 5.0)?;
        print(&p);
        points.push(p);
    }
    // 3D dynamic: ~50 s a model; the general form only in the full run.
    let models_3d = if args.quick {
        models()[..2].to_vec()
    } else {
        models()
    };
    for model in models_3d {
        let p = dynamic_point::<D3>(model, 24, 1.3, 2.0)?;
        print(&p);
        points.push(p);
    }
    // Convergence of the static MCG value in resolution and h/dx, along x and averaged.
    if !args.quick {
        for h in [1.3, 1.5, 2.0, 3.0] {
            for n in [20, 40, 80] {
                for along_x in [true, false] {
                    let p =
                        static_point::<D2>(PaperDissipation::MonaghanClearyGingold, n, h, along_x);
                    print(&p);
                    points.push(p);
                }
            }
            for n in [16, 24, 32] {
                for along_x in [true, false] {
                    let p =
                        static_point::<D3>(PaperDissipation::MonaghanClearyGingold, n, h, along_x);
                    print(&p);
                    points.push(p);
                }
            }
        }
        for n in [20, 40] {
            let p = dynamic_point::<D2>(PaperDissipation::MonaghanClearyGingold, n, 1.5, 5.0)?;
            print(&p);
            points.push(p);
        }
    }
    write_points(&args.out.join("points.parquet"), &points)?;
    plot(&args.out.join("kappa_vs_h.png"), &points)?;
    println!(
        "# wrote {}/points.parquet and kappa_vs_h.png",
        args.out.display()
    );
    for p in &points {
        let (model, lambda) = model_fields(p.model);
        println!(
            "RESULT case=bulk_viscosity dim={} model={model}{lambda} method={} direction={} n={} h_over_dx={} kappa_over_mu={:.4} expected={:.4} mu_eff_over_mu={:.4}",
            p.dim,
            p.method,
            p.direction,
            p.n,
            p.h_over_dx,
            p.kappa_over_mu,
            p.expected,
            p.mu_eff_over_mu
        );
    }
    Ok(())
}

fn write_points(
    path: &std::path::Path,
    points: &[Point],
) -> Result<(), Box<dyn std::error::Error>> {
    let f = |f: &dyn Fn(&Point) -> f64| points.iter().map(f).collect::<Vec<_>>();
    let lambda = |p: &Point| p.model.viscosity(MU).lambda / MU;
    write_table(
        path,
        vec![
            Column::U64("dim", points.iter().map(|p| p.dim as u64).collect()),
            Column::Str(
                "model",
                points
                    .iter()
                    .map(|p| model_fields(p.model).0.to_string())
                    .collect(),
            ),
            Column::F64("lambda_over_mu", f(&lambda)),
            Column::Str(
                "method",
                points.iter().map(|p| p.method.to_string()).collect(),
            ),
            Column::Str(
                "direction",
                points.iter().map(|p| p.direction.to_string()).collect(),
            ),
            Column::U64("n", points.iter().map(|p| p.n as u64).collect()),
            Column::F64("h_over_dx", f(&|p| p.h_over_dx)),
            Column::F64("kappa_over_mu", f(&|p| p.kappa_over_mu)),
            Column::F64("expected", f(&|p| p.expected)),
            Column::F64("mu_eff_over_mu", f(&|p| p.mu_eff_over_mu)),
        ],
    )
}

fn plot(path: &std::path::Path, points: &[Point]) -> Result<(), Box<dyn std::error::Error>> {
    use plotters::prelude::*;
    common::register_font()?;
    common::png_chart(path, (900, 600), |root| {
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(root)
            .caption(
                "MCG bulk viscosity on a lattice (static, Wendland C2)",
                ("sans-serif", 22),
            )
            .margin(16)
            .x_label_area_size(48)
            .y_label_area_size(64)
            .build_cartesian_2d(1.2..3.1, 1.2..3.0)?;
        chart
            .configure_mesh()
            .x_desc("h / dx")
            .y_desc("kappa / mu")
            .label_style(("sans-serif", 16))
            .draw()?;
        for (dim, theory, color) in [(2usize, 2.0, BLUE), (3, 5.0 / 3.0, RED)] {
            chart
                .draw_series(LineSeries::new(
                    vec![(1.2, theory), (3.1, theory)],
                    color.stroke_width(1),
                ))?
                .label(format!("{dim}D theory {theory:.3}"))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
            let finest = points
                .iter()
                .filter(|p| {
                    p.dim == dim
                        && p.method == "static"
                        && matches!(p.model, PaperDissipation::MonaghanClearyGingold)
                })
                .map(|p| p.n)
                .max()
                .unwrap_or(0);
            for (dir, filled) in [("x", false), ("averaged", true)] {
                let mut series: Vec<(f64, f64)> = points
                    .iter()
                    .filter(|p| {
                        p.dim == dim
                            && p.method == "static"
                            && p.direction == dir
                            && p.n == finest
                            && matches!(p.model, PaperDissipation::MonaghanClearyGingold)
                    })
                    .map(|p| (p.h_over_dx, p.kappa_over_mu))
                    .collect();
                series.sort_by(|a, b| a.0.total_cmp(&b.0));
                let style = if filled {
                    color.filled()
                } else {
                    color.stroke_width(2)
                };
                chart
                    .draw_series(series.iter().map(|&p| Circle::new(p, 5, style)))?
                    .label(format!(
                        "{dim}D n={finest}, {}",
                        if filled {
                            "direction-averaged"
                        } else {
                            "along x"
                        }
                    ))
                    .legend(move |(x, y)| Circle::new((x + 10, y), 5, style));
                chart.draw_series(LineSeries::new(series, color.mix(0.5)))?;
            }
        }
        chart
            .configure_series_labels()
            .legend_area_size(30)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 15))
            .draw()?;
        Ok(())
    })
}
