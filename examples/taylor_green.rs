//! 2D Taylor-Green vortex in the periodic unit box, the main scene.
//!
//! `u = -U e^{bt} cos(2 pi x) sin(2 pi y)`, `v = U e^{bt} sin(2 pi x) cos(2 pi y)`,
//! `b = -8 pi^2 / Re`; the kinetic energy decays as `e^{2bt} = exp(-16 pi^2 t / Re)`.
//! Weakly-compressible start: the masses are set so that summation density reproduces the
//! exact pressure `p = -(U^2/4)(cos 4 pi x + cos 4 pi y)` through the EOS, which avoids the
//! acoustic transient of a start at uniform density.
//!
//! ```text
//! cargo run --release --example taylor_green -- --nx 50 --t-end 0.5
//! ```

use clap::Parser;
use ecsph::prelude::*;
use ecsph::testing::lattice;
use std::f64::consts::PI;
use std::time::Instant;

#[derive(Parser, Debug)]
#[command(about = "2D Taylor-Green vortex (Re = 100 by default) with the MCG viscous term")]
struct Args {
    /// Particles per side.
    #[arg(long, default_value_t = 50)]
    nx: usize,
    /// End time (s).
    #[arg(long, default_value_t = 0.5)]
    t_end: f64,
    /// Reynolds number U L / nu.
    #[arg(long, default_value_t = 100.0)]
    re: f64,
    /// Sound speed c0 (m/s); U = 1 m/s.
    #[arg(long, default_value_t = 10.0)]
    c0: f64,
    /// Smoothing length over particle spacing.
    #[arg(long, default_value_t = 2.0)]
    h_over_dx: f64,
    /// Kernel: wendland_c2, cubic_spline, quintic_spline, gaussian.
    #[arg(long, default_value = "wendland_c2")]
    kernel: String,
    /// Dissipation model: mcg, morris.
    #[arg(long, default_value = "mcg")]
    model: String,
    /// Background pressure p_b (Pa).
    #[arg(long, default_value_t = 0.0)]
    background_pressure: f64,
    /// Number of rows of the printed table.
    #[arg(long, default_value_t = 10)]
    rows: usize,
    /// Rayon threads (0: rayon's default).
    #[arg(long, default_value_t = 0)]
    threads: usize,
}

fn exact_velocity(r: DVec2, decay: f64) -> DVec2 {
    let (x, y) = (2.0 * PI * r.x, 2.0 * PI * r.y);
    DVec2::new(-x.cos() * y.sin(), x.sin() * y.cos()) * decay
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    if args.threads > 0 {
        rayon::ThreadPoolBuilder::new()
            .num_threads(args.threads)
            .build_global()?;
    }
    let kernel =
        KernelKind::from_name(&args.kernel).ok_or(format!("unknown kernel `{}`", args.kernel))?;
    let model = match args.model.as_str() {
        "mcg" => DissipationModel::MonaghanClearyGingold,
        "morris" => DissipationModel::Morris,
        other => return Err(format!("unknown model `{other}` (mcg, morris)").into()),
    };
    if args.nx < 4 || !(args.t_end > 0.0) || !(args.re > 0.0) {
        return Err("need --nx >= 4, --t-end > 0 and --re > 0".into());
    }
    let (rho0, u0) = (1.0, 1.0);
    let mu = rho0 * u0 / args.re;
    let b = -8.0 * PI * PI / args.re;
    let dx = 1.0 / args.nx as f64;
    let eos = WeaklyCompressible::linear(rho0, args.c0)
        .with_background_pressure(args.background_pressure);

    let mut sim = Simulation::<D2>::builder()
        .name("taylor_green")
        .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
        .kernel(kernel, args.h_over_dx * dx)
        .eos(eos)
        .dissipation(model, mu)
        .build()?;
    let points = lattice::<D2>([args.nx, args.nx, 1], dx);
    sim.spawn_fluid(&points, dx, |r| exact_velocity(r, 1.0));
    sim.calibrate_masses(rho0)?;
    // m_i = rho(p_exact(r_i)) V_i: summation density then returns the exact pressure field.
    let world = sim.world_mut();
    for (r, mut m) in world.query::<(&Position<D2>, &mut Mass)>().iter_mut(world) {
        let p = -0.25 * u0 * u0 * ((4.0 * PI * r.0.x).cos() + (4.0 * PI * r.0.y).cos());
        m.0 *= 1.0 + p / (rho0 * args.c0 * args.c0);
    }
    sim.initialize()?;
    let n = sim.particle_count();
    let k0 = sim.diagnostics().kinetic;

    println!(
        "# Taylor-Green 2D: nx = {}, N = {n}, Re = {}, c0 = {}, h/dx = {}, kernel = {kernel}, model = {}",
        args.nx,
        args.re,
        args.c0,
        args.h_over_dx,
        model.name()
    );
    println!(
        "{:>10} {:>8} {:>14} {:>14} {:>10} {:>12}",
        "t", "steps", "E_k/E_k0", "exp(2bt)", "rel_err", "max|u|"
    );
    let mut times = Vec::new();
    let mut log_umax = Vec::new();
    let started = Instant::now();
    for row in 1..=args.rows {
        let t = args.t_end * row as f64 / args.rows as f64;
        sim.run_until(t)?;
        let d = sim.diagnostics();
        let exact = (2.0 * b * d.time).exp();
        println!(
            "{:>10.4} {:>8} {:>14.6e} {:>14.6e} {:>10.2e} {:>12.6e}",
            d.time,
            d.step,
            d.kinetic / k0,
            exact,
            d.kinetic / k0 / exact - 1.0,
            d.max_speed
        );
        times.push(d.time);
        log_umax.push(d.max_speed.ln());
    }
    let wall = started.elapsed().as_secs_f64();
    let steps = sim.clock().step;

    // L1 = mean | |u_i| - |u_exact(r_i, t)| | / mean |u_exact|.
    let decay = (b * sim.clock().time).exp();
    let world = sim.world_mut();
    let (mut num, mut den) = (0.0, 0.0);
    for (r, u) in world.query::<(&Position<D2>, &Velocity<D2>)>().iter(world) {
        let ue = exact_velocity(r.0, decay).length();
        num += (u.0.length() - ue).abs();
        den += ue;
    }
    let l1 = num / den;
    // Least-squares slope of log max|u| against t.
    let m = times.len() as f64;
    let (tm, lm) = (
        times.iter().sum::<f64>() / m,
        log_umax.iter().sum::<f64>() / m,
    );
    let slope = times
        .iter()
        .zip(&log_umax)
        .map(|(t, l)| (t - tm) * (l - lm))
        .sum::<f64>()
        / times.iter().map(|t| (t - tm) * (t - tm)).sum::<f64>();
    let rate = (n as f64 * steps as f64) / wall;
    println!(
        "# wall {wall:.2} s, {steps} steps, {rate:.3e} particle-steps/s, {} threads",
        rayon::current_num_threads()
    );
    println!(
        "RESULT case=taylor_green nx={} t_end={} l1={l1:.4} decay_fit={slope:.4} decay_exact={b:.4} particle_steps_per_s={rate:.3e}",
        args.nx, args.t_end
    );
    Ok(())
}
