//! The shear viscosity MCG (II.43) carries on a lattice, as a table h/dx x n x dimension x
//! kernel: the static coefficient of a shear wave `u = e_y sin(2 pi x)` along a lattice axis
//! (what a user's first periodic shear check measures) and direction-averaged (axis and
//! diagonal weighted to cancel the lattice's degree-4 anisotropy), its extrapolation in n
//! (error ~ n^-2), and the lattice quadrature factor of the fourth moment of `F`
//! (`ecsph::validation::bulk_viscosity::lattice_shear_factor`), which is what the axis value
//! converges to at fixed h/dx; the same axis value on a hexagonal lattice (2D, whose fourth
//! moments are isotropic) and on a packed arrangement (`scene::relax`, at the middle n, h/dx <= 2).
//! Each value also with the fourth-moment correction (`FourthMomentCorrected`, columns
//! `*_corrected`), which makes the lattice quadrature exact and leaves the resolution error.
//!
//! Writes `shear.parquet` into `--out` (default `out/shear_viscosity`).
//!
//! `--dynamic` instead lets the same wave decay in a simulation (kinetic energy
//! `~ exp(-2 mu_eff k^2 t / rho)`, the inviscid run's rate subtracted: what a user's periodic
//! shear test measures), Wendland C2, literal and corrected, at `--dynamic-n2` / `--dynamic-n3`.
//!
//! ```text
//! cargo run --release --features studies --example shear_viscosity
//! cargo run --release --features studies --example shear_viscosity -- --dynamic
//! ```

mod common;

use clap::Parser;
use common::{Column, write_table};
use ecsph::prelude::*;
use ecsph::validation::bulk_viscosity::{
    Arrangement, Polarization, WaveSetup, directions, lattice_shear_factor, static_coefficient,
    static_coefficient_on, static_coefficients,
};

#[derive(Parser, Debug)]
struct Args {
    /// Smoothing lengths over spacing.
    #[arg(long, value_delimiter = ',', default_value = "1.3,1.5,2,2.5,3")]
    h_over_dx: Vec<f64>,
    /// Kernels: wendland_c2, quintic, cubic, gaussian.
    #[arg(long, value_delimiter = ',', default_value = "wendland_c2,quintic")]
    kernels: Vec<String>,
    /// Particles per side in 2D.
    #[arg(long, value_delimiter = ',', default_value = "40,80,160")]
    n2: Vec<usize>,
    /// Particles per side in 3D.
    #[arg(long, value_delimiter = ',', default_value = "24,32,48")]
    n3: Vec<usize>,
    /// Relaxation iterations of the packed arrangements (0: none measured).
    #[arg(long, default_value_t = 300)]
    packed: usize,
    /// The decaying wave in a simulation instead of the static operator.
    #[arg(long)]
    dynamic: bool,
    /// Particles per side of the 2D decaying waves.
    #[arg(long, value_delimiter = ',', default_value = "32,64")]
    dynamic_n2: Vec<usize>,
    /// Particles per side of the 3D decaying waves.
    #[arg(long, value_delimiter = ',', default_value = "16,24")]
    dynamic_n3: Vec<usize>,
    /// Output directory.
    #[arg(long, default_value = "out/shear_viscosity")]
    out: std::path::PathBuf,
}

struct Row {
    dim: &'static str,
    kernel: String,
    h_over_dx: f64,
    n: usize,
    axis: f64,
    averaged: f64,
    lattice: f64,
    hexagonal: f64,
    packed: f64,
    /// The same four with the fourth-moment correction.
    corrected: [f64; 4],
}

fn sweep<D: Dim>(args: &Args, kernel: KernelKind, name: &str, ns: &[usize], rows: &mut Vec<Row>) {
    let mu = 1e-3;
    for &h_over_dx in &args.h_over_dx {
        let lattice = lattice_shear_factor::<D>(kernel, h_over_dx);
        let mut axis_by_n = Vec::new();
        for &n in ns {
            let setup = WaveSetup {
                n,
                h_over_dx,
                kernel,
                model: PaperDissipation::MonaghanClearyGingold,
                mu,
                fourth_moment: false,
            };
            let corrected_setup = WaveSetup {
                fourth_moment: true,
                ..setup
            };
            let axis = static_coefficient::<D>(&setup, [1, 0, 0], Polarization::Transverse) / mu;
            let averaged = static_coefficients::<D>(&setup).1 / mu;
            let shear_x =
                |a| static_coefficient_on::<D>(&setup, a, [1, 0, 0], Polarization::Transverse) / mu;
            let hexagonal = if D::N == 2 {
                shear_x(Arrangement::Hexagonal)
            } else {
                f64::NAN
            };
            // At the middle resolution and h/dx <= 2: the relaxation costs iterations x pairs.
            let middle = ns[ns.len() / 2];
            let packed = if args.packed > 0 && n == middle && h_over_dx <= 2.0 {
                shear_x(Arrangement::Packed(args.packed))
            } else {
                f64::NAN
            };
            let corrected_x = |a| {
                static_coefficient_on::<D>(&corrected_setup, a, [1, 0, 0], Polarization::Transverse)
                    / mu
            };
            let axis_c = corrected_x(Arrangement::Lattice);
            let averaged_c = directions::<D>()
                .iter()
                .map(|&(m, w)| {
                    w * static_coefficient::<D>(&corrected_setup, m, Polarization::Transverse)
                })
                .sum::<f64>()
                / mu;
            let hexagonal_c = if hexagonal.is_finite() {
                corrected_x(Arrangement::Hexagonal)
            } else {
                f64::NAN
            };
            let packed_c = if packed.is_finite() {
                corrected_x(Arrangement::Packed(args.packed))
            } else {
                f64::NAN
            };
            println!(
                "{} {name:>12} h/dx {h_over_dx:>4} n {n:>4}: axis {axis:.4}  averaged {averaged:.4}  lattice factor {lattice:.4}  hexagonal {hexagonal:.4}  packed {packed:.4} | corrected: axis {axis_c:.4}  averaged {averaged_c:.4}  hexagonal {hexagonal_c:.4}  packed {packed_c:.4}",
                D::NAME
            );
            axis_by_n.push((n, axis, axis_c));
            rows.push(Row {
                dim: D::NAME,
                kernel: name.to_string(),
                h_over_dx,
                n,
                axis,
                averaged,
                lattice,
                hexagonal,
                packed,
                corrected: [axis_c, averaged_c, hexagonal_c, packed_c],
            });
        }
        if let [.., (n1, a1, c1), (n2, a2, c2)] = axis_by_n[..] {
            // Richardson in n, error ~ n^-2.
            let (r1, r2) = ((n1 * n1) as f64, (n2 * n2) as f64);
            let extrapolated = (r2 * a2 - r1 * a1) / (r2 - r1);
            let extrapolated_c = (r2 * c2 - r1 * c1) / (r2 - r1);
            let last = rows.last().expect("a row per n");
            let packed_row = rows
                .iter()
                .rev()
                .find(|r| r.packed.is_finite() && r.h_over_dx == h_over_dx && r.dim == D::NAME);
            println!(
                "RESULT case=shear_viscosity dim={} kernel={name} h_over_dx={h_over_dx} n={n2} mu_eff_axis={a2:.4} mu_eff_averaged={:.4} mu_eff_axis_extrapolated={extrapolated:.4} lattice_factor={lattice:.4} mu_eff_axis_hexagonal={:.4} mu_eff_axis_packed_n{}={:.4} mu_eff_axis_corrected={c2:.4} mu_eff_averaged_corrected={:.4} mu_eff_axis_corrected_extrapolated={extrapolated_c:.4} mu_eff_axis_hexagonal_corrected={:.4} mu_eff_axis_packed_corrected={:.4}",
                D::NAME,
                last.averaged,
                last.hexagonal,
                ns[ns.len() / 2],
                packed_row.map_or(f64::NAN, |r| r.packed),
                last.corrected[1],
                last.corrected[2],
                packed_row.map_or(f64::NAN, |r| r.corrected[3]),
            );
        }
    }
}

/// The decay of `u = e_y sin(2 pi x)` along the lattice axis, literal and corrected MCG:
/// `(dim, h/dx, n, mu_eff literal, mu_eff corrected)` per run.
fn dynamic<D: Dim>(args: &Args, ns: &[usize], rows: &mut Vec<(String, f64, usize, f64, f64)>) {
    use ecsph::validation::bulk_viscosity::{DynamicSetup, dynamic_coefficient};
    let mu = 1e-3;
    for &h_over_dx in &args.h_over_dx {
        for &n in ns {
            let measure = |fourth_moment| {
                let setup = DynamicSetup {
                    wave: WaveSetup {
                        n,
                        h_over_dx,
                        kernel: KernelKind::WendlandC2,
                        model: PaperDissipation::MonaghanClearyGingold,
                        mu,
                        fourth_moment,
                    },
                    c0: 2.0,
                    amplitude: 2e-3,
                    decay_times: 0.3,
                };
                dynamic_coefficient::<D>(&setup, [1, 0, 0], Polarization::Transverse)
                    .map_or(f64::NAN, |d| d.coefficient / mu)
            };
            let started = std::time::Instant::now();
            let (literal, corrected) = (measure(false), measure(true));
            println!(
                "{} dynamic h/dx {h_over_dx:>4} n {n:>4}: mu_eff/mu literal {literal:.4}  corrected {corrected:.4}  ({:.1} s)",
                D::NAME,
                started.elapsed().as_secs_f64()
            );
            println!(
                "RESULT case=shear_viscosity_dynamic dim={} kernel=wendland_c2 h_over_dx={h_over_dx} n={n} mu_eff_axis={literal:.4} mu_eff_axis_corrected={corrected:.4}",
                D::NAME
            );
            rows.push((D::NAME.to_string(), h_over_dx, n, literal, corrected));
        }
    }
}

fn main() -> std::process::ExitCode {
    common::exit(run())
}

fn run() -> Result<(), Box<dyn std::error::Error>> {
    common::init_logging();
    let args = Args::parse();
    std::fs::create_dir_all(&args.out)?;
    if args.dynamic {
        let mut rows = Vec::new();
        dynamic::<D2>(&args, &args.dynamic_n2, &mut rows);
        dynamic::<D3>(&args, &args.dynamic_n3, &mut rows);
        write_table(
            &args.out.join("shear_dynamic.parquet"),
            vec![
                Column::Str("dim", rows.iter().map(|r| r.0.clone()).collect()),
                Column::F64("h_over_dx", rows.iter().map(|r| r.1).collect()),
                Column::U64("n", rows.iter().map(|r| r.2 as u64).collect()),
                Column::F64("mu_eff_axis", rows.iter().map(|r| r.3).collect()),
                Column::F64("mu_eff_axis_corrected", rows.iter().map(|r| r.4).collect()),
            ],
        )?;
        return Ok(());
    }
    let mut rows = Vec::new();
    for name in &args.kernels {
        let kernel = match name.as_str() {
            "wendland_c2" => KernelKind::WendlandC2,
            "quintic" => KernelKind::QuinticSpline,
            "cubic" => KernelKind::CubicSpline,
            other => KernelKind::from_name(other).ok_or_else(|| {
                format!(
                    "unknown kernel `{other}` (wendland_c2, quintic, cubic, gaussian, wendland_c4, wendland_c6)"
                )
            })?,
        };
        sweep::<D2>(&args, kernel, name, &args.n2, &mut rows);
        sweep::<D3>(&args, kernel, name, &args.n3, &mut rows);
    }
    write_table(
        &args.out.join("shear.parquet"),
        vec![
            Column::Str("dim", rows.iter().map(|r| r.dim.to_string()).collect()),
            Column::Str("kernel", rows.iter().map(|r| r.kernel.clone()).collect()),
            Column::F64("h_over_dx", rows.iter().map(|r| r.h_over_dx).collect()),
            Column::U64("n", rows.iter().map(|r| r.n as u64).collect()),
            Column::F64("mu_eff_axis", rows.iter().map(|r| r.axis).collect()),
            Column::F64("mu_eff_averaged", rows.iter().map(|r| r.averaged).collect()),
            Column::F64("lattice_factor", rows.iter().map(|r| r.lattice).collect()),
            Column::F64(
                "mu_eff_axis_hexagonal",
                rows.iter().map(|r| r.hexagonal).collect(),
            ),
            Column::F64(
                "mu_eff_axis_packed",
                rows.iter().map(|r| r.packed).collect(),
            ),
            Column::F64(
                "mu_eff_axis_corrected",
                rows.iter().map(|r| r.corrected[0]).collect(),
            ),
            Column::F64(
                "mu_eff_averaged_corrected",
                rows.iter().map(|r| r.corrected[1]).collect(),
            ),
            Column::F64(
                "mu_eff_axis_hexagonal_corrected",
                rows.iter().map(|r| r.corrected[2]).collect(),
            ),
            Column::F64(
                "mu_eff_axis_packed_corrected",
                rows.iter().map(|r| r.corrected[3]).collect(),
            ),
        ],
    )?;
    Ok(())
}
