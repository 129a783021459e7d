//! Conservation laws of the full step: linear momentum (every model), angular momentum
//! (MCG only, II.24-II.25), and total energy with entropy heating (II.7-II.12).

use crate::common::*;
use ecsph::prelude::*;
use ecsph::testing::{SplitMix64, hex_lattice};

/// (a) Periodic box, perturbed lattice, random velocities: every pair force is
/// antisymmetric, so `sum m u` stays at its initial value to round-off for every model.
#[test]
fn linear_momentum_is_conserved_by_every_model() {
    let mu = 2e-3;
    for model in all_models(mu) {
        let mut sim = periodic_box(
            24,
            1.5,
            Some(model),
            mu,
            None,
            WeaklyCompressible::linear(1.0, 10.0),
            TimeStepping::default(),
        );
        set_velocities(&mut sim, 0.5, 3, |_| DVec2::new(0.2, -0.1));
        sim.run_steps(40).unwrap();
        let log = sim.diagnostics_log();
        let p0 = log[0].momentum;
        // Scale: sum m |u|, about 0.5 kg m/s here; f64 sums of 576 terms per step.
        let scale: f64 = 0.5;
        for d in log {
            assert!(
                (d.momentum - p0).length() < 1e-13 * scale,
                "{model:?} step {}: dp = {}",
                d.step,
                d.momentum - p0
            );
        }
        assert!(log.last().unwrap().dissipation > 0.0);
    }
}

/// A free blob (unbounded domain, no walls) of radius 0.5 m on a hexagonal lattice, in
/// rigid rotation `omega = 1 rad/s` plus 5% noise.
fn rotating_blob(model: PaperDissipation, mu: f64) -> Simulation<D2> {
    let dx = 0.04;
    let mut sim = Simulation::<D2>::builder()
        .domain(Domain::unbounded())
        .kernel(KernelKind::WendlandC2, 1.5 * dx)
        .eos(WeaklyCompressible::linear(1.0, 10.0))
        .paper_dissipation(model, mu)
        .build()
        .unwrap();
    let pts: Vec<DVec2> = hex_lattice(30, 34, dx)
        .into_iter()
        .map(|p| p - DVec2::new(0.6, 0.5))
        .filter(|p| p.length() < 0.5)
        .collect();
    sim.spawn_fluid(&pts, dx, |_| DVec2::ZERO);
    sim.calibrate_masses(1.0).unwrap();
    let mut rng = SplitMix64::new(5);
    let world = sim.world_mut();
    for (r, mut u) in world
        .query::<(&Position<D2>, &mut Velocity<D2>)>()
        .iter_mut(world)
    {
        u.0 = DVec2::new(-r.0.y, r.0.x) + rng.vector::<DVec2>() * 0.05;
    }
    sim
}

/// Relative change of `L_z` over the run, against `sum m |r| |u|`.
fn angular_drift(model: PaperDissipation, mu: f64, steps: u64) -> f64 {
    let mut sim = rotating_blob(model, mu);
    sim.run_steps(steps).unwrap();
    let log = sim.diagnostics_log();
    let l0 = log[0].angular_momentum.z;
    log.iter()
        .map(|d| ((d.angular_momentum.z - l0) / l0).abs())
        .fold(0.0, f64::max)
}

/// (b) MCG forces are central: `L` is conserved to round-off. Morris and `lambda != mu` are
/// not: their pair force along `u_ij` exerts a torque, here at the blob's free surface, where
/// the rigid rotation meets an incomplete kernel support, and at the noise.
#[test]
fn angular_momentum_conserved_by_mcg_only() {
    let mu = 1e-2;
    let steps = 60;
    let mcg = angular_drift(PaperDissipation::MonaghanClearyGingold, mu, steps);
    assert!(mcg < 1e-12, "MCG: |dL/L| = {mcg:.3e}");
    let morris = angular_drift(PaperDissipation::Morris, mu, steps);
    let lambda0 = angular_drift(PaperDissipation::Newtonian { lambda: 0.0 }, mu, steps);
    let lambda_mu = angular_drift(PaperDissipation::Newtonian { lambda: mu }, mu, steps);
    eprintln!(
        "|dL/L|: mcg {mcg:.3e}, morris {morris:.3e}, lambda=0 {lambda0:.3e}, lambda=mu {lambda_mu:.3e}"
    );
    assert!(
        morris > 1e-5,
        "Morris should lose angular momentum: {morris:.3e}"
    );
    assert!(
        lambda0 > 1e-5,
        "lambda = 0 should lose angular momentum: {lambda0:.3e}"
    );
    // lambda = mu is MCG written through III.55: conserved to round-off too.
    assert!(lambda_mu < 1e-12, "lambda = mu: {lambda_mu:.3e}");
}

/// The same in 3D: a free ball of radius 0.5 m spinning about a tilted axis, plus noise.
#[test]
fn angular_momentum_conserved_by_mcg_in_3d() {
    let dx = 0.1;
    let run = |model| {
        let mut sim = Simulation::<D3>::builder()
            .kernel(KernelKind::WendlandC2, 1.3 * dx)
            .eos(WeaklyCompressible::linear(1.0, 10.0))
            .paper_dissipation(model, 2e-2)
            .build()
            .unwrap();
        let pts: Vec<DVec3> = ecsph::testing::lattice::<D3>([10, 10, 10], dx)
            .into_iter()
            .map(|p| p - DVec3::splat(0.5))
            .filter(|p| p.length() < 0.5)
            .collect();
        sim.spawn_fluid(&pts, dx, |_| DVec3::ZERO);
        sim.calibrate_masses(1.0).unwrap();
        let axis = DVec3::new(0.3, -0.5, 1.0);
        set_velocities(&mut sim, 0.05, 8, |r: DVec3| axis.cross(r));
        sim.run_steps(40).unwrap();
        let log = sim.diagnostics_log();
        let l0 = log[0].angular_momentum;
        log.iter()
            .map(|d| (d.angular_momentum - l0).length() / l0.length())
            .fold(0.0, f64::max)
    };
    let mcg = run(PaperDissipation::MonaghanClearyGingold);
    let morris = run(PaperDissipation::Morris);
    eprintln!("3D |dL|/|L|: mcg {mcg:.3e}, morris {morris:.3e}");
    assert!(mcg < 1e-12, "MCG 3D: {mcg:.3e}");
    assert!(morris > 1e-5, "Morris 3D: {morris:.3e}");
}

/// Maximum `|E(t) - E(0)|` over a run to `t_end` at fixed `dt`, relative to the initial
/// kinetic energy, and the fraction of kinetic energy dissipated.
fn energy_error(dt: f64, t_end: f64) -> (f64, f64) {
    let stepping = TimeStepping {
        fixed: Some(dt),
        ..Default::default()
    };
    // c_v T0 of order the kinetic energy, so that f64 round-off of the internal energy stays
    // far below the integration error being measured.
    let eos = WeaklyCompressible::linear(1.0, 10.0).with_thermal(1.0, 1.0, 0.0);
    let mut sim = periodic_box(
        20,
        1.5,
        Some(PaperDissipation::MonaghanClearyGingold),
        2e-2,
        Some(EntropyForm::PairwiseSplit),
        eos,
        stepping,
    );
    let pi2 = 2.0 * std::f64::consts::PI;
    set_velocities(&mut sim, 0.0, 0, |r| {
        DVec2::new(
            -(pi2 * r.x).cos() * (pi2 * r.y).sin(),
            (pi2 * r.x).sin() * (pi2 * r.y).cos(),
        )
    });
    let steps = (t_end / dt).round() as u64;
    sim.run_steps(steps).unwrap();
    let log = sim.diagnostics_log();
    let (e0, k0) = (log[0].total, log[0].kinetic);
    let err = log.iter().map(|d| (d.total - e0).abs()).fold(0.0, f64::max) / k0;
    (err, 1.0 - log.last().unwrap().kinetic / k0)
}

/// (c) Kinetic energy dissipated by MCG reappears as internal energy through the entropy
/// equation, so the total stays constant up to the time-integration error, which is second
/// order: halving `dt` divides it by ~4.
#[test]
fn total_energy_conserved_with_second_order_error() {
    let t_end = 0.2;
    let dt = 2e-3;
    let (e1, lost) = energy_error(dt, t_end);
    let (e2, _) = energy_error(dt / 2.0, t_end);
    let (e4, _) = energy_error(dt / 4.0, t_end);
    eprintln!(
        "kinetic energy dissipated {lost:.3}; |dE|/K0 at dt, dt/2, dt/4: {e1:.3e} {e2:.3e} {e4:.3e}; ratios {:.2} {:.2}",
        e1 / e2,
        e2 / e4
    );
    assert!(
        lost > 0.1,
        "the run must dissipate a visible share of the kinetic energy: {lost}"
    );
    assert!(
        e1 < 1e-2 * lost,
        "energy error {e1:.3e} vs dissipated {lost:.3e}"
    );
    for ratio in [e1 / e2, e2 / e4] {
        assert!(
            (3.2..5.0).contains(&ratio),
            "halving dt should divide the error by ~4, got {ratio:.2}"
        );
    }
}
