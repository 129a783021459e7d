//! The starting point: a decaying shear wave in a periodic box, written to Parquet, its decay
//! compared with the Navier-Stokes solution `u_y = U exp(-nu k^2 t) sin(k x)`.
//!
//! ```text
//! cargo run --release --example minimal
//! ```
use ecsph::prelude::*;
use std::f64::consts::PI;

fn main() -> Result<(), SphError> {
    let (n, rho0, c0, mu, u0) = (32, 1.0, 10.0, 0.01, 0.1); // kg/m^2, m/s, Pa s m, m/s
    let dx = 1.0 / n as f64;
    let k = 2.0 * PI; // one wavelength across the unit box (1/m)
    let mut sim = Simulation::<D2>::builder()
        .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
        .kernel(KernelKind::WendlandC2, 1.5 * dx)
        // Summation density, II.19, MCG (II.43) and the entropy equation (II.12).
        .scheme(Colagrossi2017::new(
            WeaklyCompressible::linear(rho0, c0),
            mu,
        ))
        .output(
            OutputConfig::new("out/minimal")
                .every_time(0.1)
                .on_existing(OnExisting::Overwrite),
        )
        .build()?;
    sim.spawn_fluid(&ecsph::scene::lattice::<D2>([n, n, 1], dx), dx, |r| {
        DVec2::new(0.0, u0 * (k * r.x).sin())
    });
    sim.calibrate_masses(rho0)?;
    sim.run_until(0.5)?;
    let files = sim.finish()?;

    // The wave's amplitude: the projection of u_y on sin(k x) over the particles.
    let mut q = sim
        .world_mut()
        .query_filtered::<(&Position<D2>, &Velocity<D2>), With<Fluid>>();
    let (sum, count) = q.iter(sim.world()).fold((0.0, 0usize), |(s, c), (r, u)| {
        (s + u.0.y * (k * r.0.x).sin(), c + 1)
    });
    let amplitude = 2.0 * sum / count as f64;
    let t = sim.clock().time;
    let exact = u0 * (-mu / rho0 * k * k * t).exp();
    let d = sim.diagnostics();
    println!("t = {t:.3} s: amplitude {amplitude:.5} m/s, Navier-Stokes {exact:.5} m/s");
    println!(
        "energy: kinetic {:.4e} J/m, internal {:+.4e} J/m, total {:.6e} J/m",
        d.kinetic, d.internal, d.total
    );
    println!(
        "{} Parquet files under out/minimal (particles/, diagnostics/)",
        files.len()
    );
    println!(
        "RESULT case=minimal n={n} t={t:.4} amplitude={amplitude:.5} exact={exact:.5} rel_error={:.3e}",
        (amplitude - exact).abs() / (u0 - exact)
    );
    Ok(())
}
