//! Measuring the viscosities a dissipation model carries (paper II.39-II.42).
//!
//! A sinusoidal velocity `u = U e sin(k . r)` in a periodic box feels the viscous force
//! density `-(2 mu + lambda) k^2 u` when `e` is along `k` (longitudinal) and `-mu k^2 u` when
//! `e` is normal to `k` (transverse). So the longitudinal coefficient `a_L = 2 mu + lambda` and
//! the transverse one `a_T = mu` give the bulk viscosity `kappa = lambda + 2 mu / n` as
//! `kappa / mu = a_L / a_T - 2 (1 - 1/n)`.
//!
//! Two measurements:
//! - **static**: the discrete force of the model on such a field on a lattice;
//! - **dynamic**: the decay of a shear wave (kinetic energy `~ exp(-2 a_T k^2 t / rho)`) and of
//!   a standing acoustic wave (wave energy `~ exp(-a_L k^2 t / rho)`) in a simulation, with
//!   the inviscid run's rate subtracted.
//!
//! On a lattice the discrete operators are anisotropic (measured on a lattice: +8% along x, -8% along the
//! diagonal for Wendland C2 at h/dx = 2). The anisotropy of a square lattice varies as
//! `cos 4 theta`, so the mean of the axis and the diagonal cancels it; on a cubic lattice the
//! weights 2/5 (axis) and 3/5 (body diagonal) cancel the cubic harmonic of degree 4. Both are
//! available as [`directions`].

use crate::components::*;
use crate::dim::{Dim, Vector};
use crate::domain::Domain;
use crate::error::SphResult;
use crate::kernel::{KernelKind, SmoothingKernel};
use crate::simulation::Simulation;
use crate::systems::dissipation::{EspanolRevenga2003, FourthMomentCorrected, PaperDissipation};
use crate::systems::eos::{EquationOfState, WeaklyCompressible};
use crate::systems::timestep::TimeStepping;
use crate::testing::{LatticeWorld, lattice};
use bevy_ecs::prelude::*;
use bevy_ecs::system::RunSystemOnce;
use std::f64::consts::PI;

/// Polarisation of the wave relative to its wave vector.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Polarization {
    /// `e` along `k`: compression, coefficient `2 mu + lambda`.
    Longitudinal,
    /// `e` normal to `k`: shear, coefficient `mu`.
    Transverse,
}

/// A wave direction `(m1, m2, m3)` (the wave vector is `2 pi m / L`) and its weight.
pub type Direction = ([i32; 3], f64);

/// Wave directions whose weighted mean cancels the lattice anisotropy of lowest degree:
/// axis and diagonal with weights 1/2 in 2D, axis and body diagonal with 2/5 and 3/5 in 3D.
pub fn directions<D: Dim>() -> Vec<Direction> {
    if D::N == 2 {
        vec![([1, 0, 0], 0.5), ([1, 1, 0], 0.5)]
    } else {
        vec![([1, 0, 0], 0.4), ([1, 1, 1], 0.6)]
    }
}

/// `kappa / mu = a_L / a_T - 2 (1 - 1/n)` in dimension `D`.
pub fn kappa_over_mu<D: Dim>(a_l: f64, a_t: f64) -> f64 {
    a_l / a_t - 2.0 * (1.0 - 1.0 / D::N as f64)
}

/// The models the paper compares: MCG (II.43), Morris (II.46) and the general form (III.55)
/// with `lambda` = -mu, 0, mu, 2 mu.
pub fn paper_models(mu: f64) -> [PaperDissipation; 6] {
    [
        PaperDissipation::MonaghanClearyGingold,
        PaperDissipation::Morris,
        PaperDissipation::Newtonian { lambda: -mu },
        PaperDissipation::Newtonian { lambda: 0.0 },
        PaperDissipation::Newtonian { lambda: mu },
        PaperDissipation::Newtonian { lambda: 2.0 * mu },
    ]
}

/// The theoretical `kappa / mu` of a model: `lambda / mu + 2 / n`.
pub fn expected_kappa_over_mu<D: Dim>(model: PaperDissipation, mu: f64) -> f64 {
    model.viscosity(mu).bulk::<D>() / mu
}

/// A wave measurement: the periodic unit box with `n` particles per side.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct WaveSetup {
    /// Particles per side.
    pub n: usize,
    /// `h / dx`.
    pub h_over_dx: f64,
    /// Kernel.
    pub kernel: KernelKind,
    /// Dissipation model.
    pub model: PaperDissipation,
    /// Shear viscosity (Pa s); density is 1 kg/m^n.
    pub mu: f64,
    /// Weight the model's pairs with the fourth-moment correction
    /// ([`FourthMomentCorrected`](crate::systems::dissipation::FourthMomentCorrected)).
    pub fourth_moment: bool,
}

/// Unit wave vector and polarisation for direction `m` (`L = 1`): `(k, e)`.
fn wave<D: Dim>(m: [i32; 3], pol: Polarization) -> (D::Vector, D::Vector) {
    let mut k = D::Vector::ZERO;
    for (i, &mi) in m.iter().enumerate().take(D::N) {
        k.set(i, 2.0 * PI * mi as f64);
    }
    let khat = k / k.length();
    let e = match pol {
        Polarization::Longitudinal => khat,
        Polarization::Transverse => {
            // A unit vector normal to k: rotate in the plane of the first two axes, which
            // works for every direction used here (m3 <= m1, m2 and m1 or m2 nonzero).
            let mut t = D::Vector::ZERO;
            t.set(0, -khat.get(1));
            t.set(1, khat.get(0));
            if D::N == 3 && t.length_squared() < 1e-24 {
                t.set(0, 1.0);
            }
            t / t.length()
        }
    };
    (k, e)
}

/// Static coefficient `a = -sum f . u / (|k|^2 sum u . u)` (Pa s) of the model's discrete force
/// density `f_i = Q_i^V / V_i` on the field `e sin(k . r)` on the periodic lattice.
pub fn static_coefficient<D: Dim>(setup: &WaveSetup, m: [i32; 3], pol: Polarization) -> f64 {
    static_coefficient_on::<D>(setup, Arrangement::Lattice, m, pol)
}

/// How the particles of a static measurement are placed.
#[derive(Copy, Clone, Debug, PartialEq)]
pub enum Arrangement {
    /// The square or cubic lattice.
    Lattice,
    /// 2D only: the hexagonal lattice ([`hex_lattice`](crate::scene::hex_lattice)), `n` points
    /// per row over the unit length along x, rows `sqrt(3)/2` spacings apart (waves along x).
    Hexagonal,
    /// The lattice perturbed by half a spacing and relaxed ([`relax`](crate::scene::relax))
    /// for this many iterations: a packed, isotropic arrangement.
    Packed(usize),
}

/// [`static_coefficient`] on the particles of `arrangement`.
pub fn static_coefficient_on<D: Dim>(
    setup: &WaveSetup,
    arrangement: Arrangement,
    m: [i32; 3],
    pol: Polarization,
) -> f64 {
    let dx = 1.0 / setup.n as f64;
    let (k, e) = wave::<D>(m, pol);
    let base = LatticeWorld::<D>::new([setup.n; 3], dx, setup.h_over_dx)
        .kernel(setup.kernel)
        .rho0(1.0);
    let mut world = match arrangement {
        Arrangement::Lattice => base.build(),
        Arrangement::Hexagonal => {
            // n points per row, dx apart, over the unit length along x; an even number of
            // rows sqrt(3)/2 dx apart, so that the box is periodic (a wave along x only).
            let rows = 2 * ((setup.n as f64 / 3f64.sqrt()).round() as usize).max(1);
            let points: Vec<D::Vector> = crate::scene::hex_lattice(setup.n, rows, dx)
                .into_iter()
                .map(|p| D::Vector::from_slice(&[p.x, p.y, 0.0][..D::N]))
                .collect();
            let mut l = D::Vector::ZERO;
            l.set(0, 1.0);
            l.set(1, rows as f64 * dx * 3f64.sqrt() / 2.0);
            base.at(points, l).build()
        }
        Arrangement::Packed(iterations) => {
            let mut points = lattice::<D>([setup.n; 3], dx);
            crate::testing::perturb(&mut points, 0.5 * dx, 7);
            let domain = Domain::<D>::periodic(D::Vector::ZERO, D::Vector::splat(1.0));
            let kernel = SmoothingKernel::new(setup.kernel, setup.h_over_dx * dx);
            crate::scene::relax::<D>(&mut points, &domain, &kernel, dx, iterations);
            base.at(points, D::Vector::splat(1.0)).build()
        }
    };
    for (r, mut u) in world
        .query::<(&Position<D>, &mut Velocity<D>)>()
        .iter_mut(&mut world)
    {
        u.0 = e * k.dot(r.0).sin();
    }
    world
        .run_system_once(crate::neighbours::find_neighbours::<D>)
        .expect("neighbours");
    world
        .run_system_once(crate::systems::density::summation_density::<D>)
        .expect("density");
    if setup.fourth_moment {
        setup
            .model
            .run_corrected_once::<D>(&mut world, setup.mu)
            .expect("dissipation");
    } else {
        setup
            .model
            .run_once::<D>(&mut world, setup.mu)
            .expect("dissipation");
    }
    let (mut fu, mut uu) = (0.0, 0.0);
    for (u, q, v) in world
        .query::<(&Velocity<D>, &ViscousForce<D>, &Volume)>()
        .iter(&world)
    {
        fu += (q.0 / v.0).dot(u.0);
        uu += u.0.dot(u.0);
    }
    -fu / (k.length_squared() * uu)
}

/// Direction-averaged static `(a_L, a_T)` (Pa s).
pub fn static_coefficients<D: Dim>(setup: &WaveSetup) -> (f64, f64) {
    directions::<D>()
        .iter()
        .fold((0.0, 0.0), |(l, t), &(m, w)| {
            (
                l + w * static_coefficient::<D>(setup, m, Polarization::Longitudinal),
                t + w * static_coefficient::<D>(setup, m, Polarization::Transverse),
            )
        })
}

/// The outcome of one decaying-wave run.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct Decay {
    /// Fitted rate `d ln E / dt` of the viscous run (1/s).
    pub rate: f64,
    /// The same for the inviscid run (1/s), the integrator's own damping.
    pub background: f64,
    /// The coefficient it implies (Pa s).
    pub coefficient: f64,
}

/// Parameters of a dynamic (decaying-wave) measurement.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct DynamicSetup {
    /// The wave and model.
    pub wave: WaveSetup,
    /// Sound speed (m/s).
    pub c0: f64,
    /// Velocity amplitude (m/s); keep `U / c0 ~ 1e-3` for a linear wave.
    pub amplitude: f64,
    /// Run length, in units of the viscous decay time of the measured energy.
    pub decay_times: f64,
}

/// Wave energy `sum m u^2/2 + sum m (e(rho, s) - e(rho0, s))` (J): kinetic plus the
/// compression energy, exact for the liquid EOS (its thermal part cancels).
fn wave_energy<D: Dim>(sim: &mut Simulation<D>, eos: &WeaklyCompressible) -> f64 {
    let world = sim.world_mut();
    world
        .query_filtered::<(&Mass, &Velocity<D>, &Density, &Entropy), With<Fluid>>()
        .iter(world)
        .map(|(m, u, rho, s)| {
            m.0 * (0.5 * u.0.length_squared() + eos.energy(rho.0, s.0) - eos.energy(eos.rho0, s.0))
        })
        .sum()
}

/// Least-squares solution of `sum_j A_ij x_j = b_i` for a small dense system (Gaussian
/// elimination with partial pivoting).
fn solve(mut a: Vec<Vec<f64>>, mut b: Vec<f64>) -> Vec<f64> {
    let n = b.len();
    for c in 0..n {
        let p = (c..n)
            .max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))
            .expect("rows");
        a.swap(c, p);
        b.swap(c, p);
        let (top, rest) = a.split_at_mut(c + 1);
        let pivot = &top[c];
        for (offset, row) in rest.iter_mut().enumerate() {
            let f = row[c] / pivot[c];
            for (x, p) in row[c..].iter_mut().zip(&pivot[c..]) {
                *x -= f * p;
            }
            b[c + 1 + offset] -= f * b[c];
        }
    }
    let mut x = vec![0.0; n];
    for c in (0..n).rev() {
        x[c] = (b[c] - (c + 1..n).map(|k| a[c][k] * x[k]).sum::<f64>()) / a[c][c];
    }
    x
}

/// Fits `ln E = a + rate t [+ c sin(2 w t) + d cos(2 w t)]` and returns `rate`. A standing
/// acoustic wave's energy carries a small oscillation at twice its frequency `w` (the
/// kinetic/compression split is not exact at every instant); fitting it out removes its
/// bias on windows of a few periods. `w = None` fits a line.
pub fn fit_rate(samples: &[(f64, f64)], w: Option<f64>) -> f64 {
    let basis = |t: f64| -> Vec<f64> {
        match w {
            Some(w) => vec![1.0, t, (2.0 * w * t).sin(), (2.0 * w * t).cos()],
            None => vec![1.0, t],
        }
    };
    let m = basis(0.0).len();
    let mut ata = vec![vec![0.0; m]; m];
    let mut atb = vec![0.0; m];
    for &(t, y) in samples {
        let phi = basis(t);
        for i in 0..m {
            atb[i] += phi[i] * y;
            for j in 0..m {
                ata[i][j] += phi[i] * phi[j];
            }
        }
    }
    solve(ata, atb)[1]
}

/// Runs the wave with viscosity `mu` (0 for the background) and fits `d ln E / dt`.
fn decay_rate<D: Dim>(
    setup: &DynamicSetup,
    m: [i32; 3],
    pol: Polarization,
    mu: f64,
    t_end: f64,
) -> SphResult<f64> {
    let w = &setup.wave;
    let dx = 1.0 / w.n as f64;
    let eos = WeaklyCompressible::linear(1.0, setup.c0);
    let mut b = Simulation::<D>::builder()
        .domain(Domain::periodic(D::Vector::ZERO, D::Vector::splat(1.0)))
        .kernel(w.kernel, w.h_over_dx * dx)
        .eos(eos)
        .time_stepping(TimeStepping::default());
    match w.model {
        _ if mu == 0.0 => {}
        // The paper's table includes lambda = -mu in 3D (kappa = -mu/3): measured on purpose.
        PaperDissipation::Newtonian { lambda } => {
            let model = EspanolRevenga2003::new(mu, lambda).allowing_negative_bulk_viscosity();
            b = if w.fourth_moment {
                b.add_plugin(FourthMomentCorrected(model))
            } else {
                b.dissipation(model)
            };
        }
        model if w.fourth_moment => b = b.add_boxed_plugin(model.corrected_plugin(mu)),
        model => b = b.paper_dissipation(model, mu),
    }
    let mut sim = b.build()?;
    let (k, e) = wave::<D>(m, pol);
    let amp = setup.amplitude;
    sim.spawn_fluid(&lattice::<D>([w.n; 3], dx), dx, |r| {
        e * (amp * k.dot(r).sin())
    });
    sim.calibrate_masses(1.0)?;
    sim.initialize()?;
    let samples = 60;
    let mut pts = Vec::with_capacity(samples + 1);
    pts.push((0.0, wave_energy(&mut sim, &eos).ln()));
    for s in 1..=samples {
        sim.run_until(t_end * s as f64 / samples as f64)?;
        pts.push((sim.clock().time, wave_energy(&mut sim, &eos).ln()));
    }
    let omega = match pol {
        Polarization::Longitudinal => Some(setup.c0 * k.length()),
        Polarization::Transverse => None,
    };
    Ok(fit_rate(&pts, omega))
}

/// Dynamic coefficient for one direction and polarisation: shear waves lose kinetic energy
/// at `2 a_T k^2 / rho`, acoustic waves lose wave energy at `a_L k^2 / rho` (`rho = 1`).
pub fn dynamic_coefficient<D: Dim>(
    setup: &DynamicSetup,
    m: [i32; 3],
    pol: Polarization,
) -> SphResult<Decay> {
    let (k, _) = wave::<D>(m, pol);
    let k2 = k.length_squared();
    let factor = match pol {
        Polarization::Transverse => 2.0,
        Polarization::Longitudinal => 1.0,
    };
    let nominal = match pol {
        Polarization::Transverse => setup.wave.mu,
        Polarization::Longitudinal => setup.wave.model.viscosity(setup.wave.mu).longitudinal(),
    };
    let t_end = setup.decay_times / (factor * nominal * k2);
    let rate = decay_rate::<D>(setup, m, pol, setup.wave.mu, t_end)?;
    let background = decay_rate::<D>(setup, m, pol, 0.0, t_end)?;
    Ok(Decay {
        rate,
        background,
        coefficient: -(rate - background) / (factor * k2),
    })
}

/// Direction-averaged dynamic `(a_L, a_T)` (Pa s).
pub fn dynamic_coefficients<D: Dim>(setup: &DynamicSetup) -> SphResult<(f64, f64)> {
    let mut out = (0.0, 0.0);
    for (m, w) in directions::<D>() {
        out.0 += w * dynamic_coefficient::<D>(setup, m, Polarization::Longitudinal)?.coefficient;
        out.1 += w * dynamic_coefficient::<D>(setup, m, Polarization::Transverse)?.coefficient;
    }
    Ok(out)
}

/// The kernel support used by the setup, for reports (m).
pub fn support_radius(setup: &WaveSetup) -> f64 {
    SmoothingKernel::new(setup.kernel, setup.h_over_dx / setup.n as f64).radius()
}

/// The lattice quadrature of MCG's shear term along a lattice axis: `(n + 2) sum_j V F(r_j)
/// x_j^2 y_j^2 / r_j^2` over an infinite cubic lattice of spacing `dx = 1`, with the volume
/// `V = 1 / sum_j W(r_j)` summation density gives there (II.16, self term included), whose
/// continuum value is 1.
///
/// For `u = e_y sin(k x)` the MCG force `(n+2) mu sum_j F V_j (u_ij . r_ij) r_ij / r_ij^2`
/// reads, to leading order in `k`, `-mu k^2 u` times this sum: the fourth moment of `F` on the
/// lattice. The second moment `sum V F r^2 = n` is isotropic on any cubic lattice, the fourth
/// is not (cubic symmetry allows a term in `sum_k e_k^4`), so this factor is the part of the
/// axis shear viscosity that refinement at fixed `h/dx` does not remove.
pub fn lattice_shear_factor<D: Dim>(kernel: KernelKind, h_over_dx: f64) -> f64 {
    let k = crate::kernel::SmoothingKernel::new(kernel, h_over_dx);
    let reach = k.radius().ceil() as i32;
    let third = if D::N == 3 { reach } else { 0 };
    let (mut sum, mut w) = (0.0, k.w::<D>(0.0));
    for i in -reach..=reach {
        for j in -reach..=reach {
            for l in -third..=third {
                let (x, y, z) = (i as f64, j as f64, l as f64);
                let r2 = x * x + y * y + z * z;
                if r2 == 0.0 || r2 >= k.radius() * k.radius() {
                    continue;
                }
                sum += k.f::<D>(r2.sqrt()) * x * x * y * y / r2;
                w += k.w::<D>(r2.sqrt());
            }
        }
    }
    (D::N as f64 + 2.0) * sum / w
}
