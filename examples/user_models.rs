//! New models from outside the crate: Monaghan's (1992) artificial viscosity as a
//! [`DissipationModel`] and a Tait liquid as an [`EquationOfState`], written here with
//! ecsph's public API only, run on a decaying shear wave and written to Parquet.
//!
//! ```text
//! cargo run --release --example user_models
//! cargo run --release --example user_models -- --nx 64 --alpha 0.05
//! ```
//!
//! Monaghan (1992, Annu. Rev. Astron. Astrophys. 30, 543) adds to the momentum equation
//! `-sum_j m_i m_j Pi_ij grad_i W_ij` with `Pi_ij = -alpha c h (u_ij . r_ij) / (rho_ij (r_ij^2 +
//! eps h^2))`. With the reference density and sound speed in place of the pair means, its
//! pair force is `Q_ij = -alpha c0 h rho0 F(r_ij) V_i V_j (u_ij . r_ij) r_ij / (r_ij^2 + eps h^2)`:
//! the MCG form (II.43) with `2 (n+2) mu = alpha c0 h rho0`, i.e. a kinematic viscosity
//! `nu = alpha c0 h / (2 (n+2))` (`alpha c0 h / 8` in 2D; Monaghan 2005). The example checks
//! that the shear wave `u_y = U sin(2 pi x / L)` decays at that rate, against the built-in MCG at
//! the same `mu`, and that the Tait liquid's pressure matches the closed form.
//!
//! Writes `out/user_models/particles/`, `out/user_models/diagnostics/`.

use clap::Parser;
use ecsph::prelude::*;
use std::f64::consts::PI;

/// Monaghan's (1992) artificial viscosity with the reference density and sound speed.
#[derive(Resource, Copy, Clone, Debug)]
struct Monaghan1992 {
    /// `alpha` (dimensionless).
    alpha: f64,
    /// Reference sound speed `c0` (m/s).
    c0: f64,
    /// Smoothing length `h` (m).
    h: f64,
    /// Reference density `rho0` (kg/m^n).
    rho0: f64,
    /// `eps` in `r^2 + eps h^2` (keeps the force finite for close pairs; 0.01 usual).
    eps: f64,
    /// The dimension `n` (for the equivalent viscosity).
    n: usize,
    /// Only approaching pairs (`u_ij . r_ij < 0`), as in the shock-capturing original.
    approaching_only: bool,
}

impl DissipationModel for Monaghan1992 {
    fn name(&self) -> &'static str {
        if self.approaching_only {
            "monaghan1992_approaching"
        } else {
            "monaghan1992"
        }
    }
    /// The MCG-equivalent `mu = alpha c0 h rho0 / (2 (n+2))`, `lambda = mu` (Pa s).
    fn viscosity(&self) -> Viscosity {
        let mu = self.alpha * self.c0 * self.h * self.rho0 / (2.0 * (self.n as f64 + 2.0));
        Viscosity { mu, lambda: mu }
    }
    #[inline(always)]
    fn pair<V: Vector>(&self, uij: V, rij: V, r2: f64) -> V {
        let ur = uij.dot(rij);
        if self.approaching_only && ur >= 0.0 {
            return V::ZERO;
        }
        let c = self.alpha * self.c0 * self.h * self.rho0;
        rij * (-c * ur / (r2 + self.eps * self.h * self.h))
    }
}

/// A Tait liquid, `p = B ((rho/rho0)^gamma - 1)` with `B = rho0 c0^2 / gamma` (Pa), plus a
/// thermal part `c_v T0 exp(s / c_v)`: `e(rho, s) = B [(rho^(gamma-1) - rho0^(gamma-1)) /
/// ((gamma-1) rho0^gamma) + 1/rho - 1/rho0] + c_v T0 exp(s / c_v)` (J/kg), so that
/// `p = rho^2 de/drho` and `T = de/ds = T0 exp(s / c_v)` exactly.
#[derive(Resource, Copy, Clone, Debug)]
struct TaitLiquid {
    rho0: f64,
    c0: f64,
    gamma: f64,
    cv: f64,
    t0: f64,
}

impl TaitLiquid {
    fn b(&self) -> f64 {
        self.rho0 * self.c0 * self.c0 / self.gamma
    }
}

impl EquationOfState for TaitLiquid {
    fn energy(&self, rho: f64, s: f64) -> f64 {
        let g = self.gamma;
        let mech = self.b()
            * ((rho.powf(g - 1.0) - self.rho0.powf(g - 1.0)) / ((g - 1.0) * self.rho0.powf(g))
                + 1.0 / rho
                - 1.0 / self.rho0);
        mech + self.cv * self.t0 * (s / self.cv).exp()
    }
    fn state(&self, rho: f64, s: f64) -> ThermoState {
        let ratio = (rho / self.rho0).powf(self.gamma);
        let t = self.t0 * (s / self.cv).exp();
        ThermoState {
            energy: self.energy(rho, s),
            pressure: self.b() * (ratio - 1.0),
            temperature: t,
            sound_speed: (self.b() * self.gamma * ratio / rho).sqrt(),
        }
    }
    fn reference_density(&self) -> f64 {
        self.rho0
    }
    fn reference_sound_speed(&self) -> f64 {
        self.c0
    }
    fn entropy_for_temperature(&self, _rho: f64, t: f64) -> f64 {
        self.cv * (t / self.t0).ln()
    }
    fn describe(&self) -> String {
        format!(
            "user tait: rho0={}, c0={}, gamma={}, cv={}, T0={}",
            self.rho0, self.c0, self.gamma, self.cv, self.t0
        )
    }
}

#[derive(Parser, Debug)]
struct Args {
    /// Particles per side of the periodic unit box.
    #[arg(long, default_value_t = 32)]
    nx: usize,
    /// `alpha` of the artificial viscosity.
    #[arg(long, default_value_t = 0.1)]
    alpha: f64,
    /// `h / dx`.
    #[arg(long, default_value_t = 2.0)]
    h_over_dx: f64,
    /// Simulated time (s).
    #[arg(long, default_value_t = 1.0)]
    t_end: f64,
    /// Output directory.
    #[arg(long, default_value = "out/user_models")]
    out: std::path::PathBuf,
    /// Each snapshot also as VTK for ParaView (`vtk/*.vtu`, opened through `particles.pvd`).
    #[arg(long)]
    vtk: bool,
}

const RHO0: f64 = 1000.0;
const C0: f64 = 10.0;
const U: f64 = 1e-2;

/// Runs the shear wave with dissipation `model` and returns the fitted decay rate of its
/// amplitude (1/s), `nu k^2` in theory.
fn decay_rate<M: DissipationModel>(
    args: &Args,
    model: M,
    output: Option<OutputConfig>,
) -> SphResult<f64> {
    let dx = 1.0 / args.nx as f64;
    let eos = TaitLiquid {
        rho0: RHO0,
        c0: C0,
        gamma: 7.0,
        cv: 4186.0,
        t0: 293.15,
    };
    let mut b = Simulation::<D2>::builder()
        .name("user_models")
        .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
        .kernel(KernelKind::WendlandC2, args.h_over_dx * dx)
        .eos(eos)
        .dissipation(model)
        .entropy(EntropyForm::PairwiseSplit)
        // Ctrl-C / SIGTERM end the step, write a final snapshot, and return an error naming it.
        .stop_on_signals();
    if let Some(o) = output {
        b = b.output(o);
    }
    let mut sim = b.build()?;
    let pts = ecsph::scene::lattice::<D2>([args.nx, args.nx, 1], dx);
    sim.spawn_fluid(&pts, dx, |r| DVec2::new(0.0, U * (2.0 * PI * r.x).sin()));
    let amplitude = |sim: &mut Simulation<D2>| {
        let w = sim.world_mut();
        let (mut num, mut den) = (0.0, 0.0);
        for (r, u, m) in w.query::<(&Position<D2>, &Velocity<D2>, &Mass)>().iter(w) {
            let s = (2.0 * PI * r.0.x).sin();
            num += m.0 * u.0.y * s;
            den += m.0 * s * s;
        }
        num / den
    };
    let mut samples = vec![(0.0, amplitude(&mut sim))];
    for k in 1..=10 {
        sim.run_until(args.t_end * k as f64 / 10.0)?;
        samples.push((sim.clock().time, amplitude(&mut sim)));
    }
    sim.finish()?;
    // Least-squares slope of ln A(t).
    let n = samples.len() as f64;
    let (st, sl) = samples
        .iter()
        .fold((0.0, 0.0), |(a, b), (t, x)| (a + t, b + x.ln()));
    let (mt, ml) = (st / n, sl / n);
    let (sxy, sxx) = samples.iter().fold((0.0, 0.0), |(a, b), (t, x)| {
        (a + (t - mt) * (x.ln() - ml), b + (t - mt) * (t - mt))
    });
    Ok(-sxy / sxx)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let dx = 1.0 / args.nx as f64;
    let h = args.h_over_dx * dx;
    let k2 = (2.0 * PI).powi(2);

    // The equation of state against its closed form and the library's own Tait liquid.
    let tait = TaitLiquid {
        rho0: RHO0,
        c0: C0,
        gamma: 7.0,
        cv: 4186.0,
        t0: 293.15,
    };
    let builtin = WeaklyCompressible::tait(RHO0, C0, 7.0);
    let rho = 1.01 * RHO0;
    let p_err = (tait.state(rho, 0.0).pressure - builtin.state(rho, 0.0).pressure).abs()
        / builtin.state(rho, 0.0).pressure;
    println!("Tait liquid: p(1.01 rho0) relative to the library's Tait: {p_err:.1e}");

    let av = Monaghan1992 {
        alpha: args.alpha,
        c0: C0,
        h,
        rho0: RHO0,
        eps: 0.01,
        n: 2,
        approaching_only: false,
    };
    let nu = av.viscosity().mu / RHO0;
    let mut output = OutputConfig::new(&args.out)
        .every_time(args.t_end / 4.0)
        .on_existing(OnExisting::Overwrite);
    if args.vtk {
        output = output.vtk(VtkFormat::Zlib);
    }
    let rate_av = decay_rate(&args, av, Some(output))?;
    let rate_mcg = decay_rate(&args, MonaghanClearyGingold::new(av.viscosity().mu), None)?;
    let rate_switch = decay_rate(
        &args,
        Monaghan1992 {
            approaching_only: true,
            ..av
        },
        None,
    )?;
    println!(
        "shear wave, nx {}, h/dx {}: nu = alpha c0 h / 8 = {nu:.4e} m^2/s",
        args.nx, args.h_over_dx
    );
    println!(
        "  monaghan1992 nu_eff = {:.4e} ({:.3} of nu), built-in MCG at the same mu {:.4e} ({:.3}), approaching pairs only {:.4e} ({:.3})",
        rate_av / k2,
        rate_av / (nu * k2),
        rate_mcg / k2,
        rate_mcg / (nu * k2),
        rate_switch / k2,
        rate_switch / (nu * k2)
    );
    println!("Parquet: {}", args.out.display());
    println!(
        "RESULT case=user_models nx={} h_over_dx={} alpha={} nu={nu:.6e} nu_eff_monaghan1992={:.6e} nu_eff_mcg={:.6e} nu_eff_approaching_only={:.6e} tait_p_rel_err={p_err:.1e}",
        args.nx,
        args.h_over_dx,
        args.alpha,
        rate_av / k2,
        rate_mcg / k2,
        rate_switch / k2
    );
    Ok(())
}
