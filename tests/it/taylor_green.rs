//! Taylor-Green vortex, Re = 100, t = 0.5: the paper's model started on a regular lattice is
//! inaccurate (the stretched lattice breaks up at t ~ 0.15 s), particle shifting repairs part
//! of it at the price of energy conservation, and the same model started from a packed
//! arrangement is the most accurate and conserves energy. With the entropy equation the
//! energy budget closes in every case, once the shift's own work is counted.

use ecsph::systems::shifting::ShiftingWork;
use ecsph::validation::SceneBuild;
use ecsph::validation::taylor_green::{TaylorGreen, log_slope};

struct Run {
    l1: f64,
    decay: f64,
    /// `max |E(t) - E(0) - W_shift(t)| / E_k(0)` over the sampled times.
    budget: f64,
    /// `W_shift(t_end) / E_k(0)`.
    shift_work: f64,
}

fn run(scene: &TaylorGreen) -> Run {
    let mut sim = scene.build(None).unwrap();
    let d0 = sim.diagnostics().clone();
    let mut samples = Vec::new();
    let mut budget: f64 = 0.0;
    let mut shift_work = 0.0;
    for k in 1..=10 {
        sim.run_until(0.05 * k as f64).unwrap();
        let d = sim.diagnostics().clone();
        samples.push((sim.clock().time, d.max_speed));
        shift_work = sim
            .world()
            .get_resource::<ShiftingWork>()
            .map_or(0.0, |w| w.total());
        budget = budget.max((d.total - d0.total - shift_work).abs() / d0.kinetic);
    }
    Run {
        l1: scene.l1_error(&mut sim),
        decay: log_slope(&samples),
        budget,
        shift_work: shift_work / d0.kinetic,
    }
}

#[test]
fn packed_start_reaches_the_accuracy_target_where_the_lattice_start_fails() {
    let packed_scene = TaylorGreen::packed();
    let packed = run(&packed_scene);
    let default_scene = TaylorGreen::default();
    let best = run(&default_scene);
    let lattice = run(&TaylorGreen::lattice());
    let shifted = run(&TaylorGreen::shifting());
    let b = packed_scene.decay_rate();
    eprintln!(
        "nx = 50: L1 lattice {:.4}, shifted {:.4}, packed {:.4}, default {:.4} (budget {:.2e}); decay fit packed {:.4} (exact {b:.4}); energy budget lattice {:.2e}, shifted {:.2e} (shift work {:.4} E_k0), packed {:.2e}",
        lattice.l1,
        shifted.l1,
        packed.l1,
        best.l1,
        best.budget,
        packed.decay,
        lattice.budget,
        shifted.budget,
        shifted.shift_work,
        packed.budget
    );
    // The accuracy target at nx 50 is PySPH's best scheme on this vortex, 0.061
    // (BENCHMARKS.md, peers): the shifted lattice, the packed start and the default meet it,
    // in that order of accuracy (VALIDATION.md: 0.0283, 0.0139, 0.0090), while the regular
    // lattice start breaks up (0.34): an order of magnitude worse than the packed start.
    const PYSPH_BEST: f64 = 0.061;
    assert!(
        lattice.l1 > 10.0 * packed.l1,
        "lattice L1 {} against packed {}",
        lattice.l1,
        packed.l1
    );
    assert!(shifted.l1 < PYSPH_BEST, "shifted L1 {}", shifted.l1);
    assert!(
        best.l1 < packed.l1 && packed.l1 < shifted.l1,
        "default {}, packed {}, shifted {}",
        best.l1,
        packed.l1,
        shifted.l1
    );
    assert!(best.budget < 1e-4, "default energy budget {}", best.budget);
    assert!(
        (packed.decay / b - 1.0).abs() < 0.1,
        "decay fit {} vs {b}",
        packed.decay
    );
    // Energy (II.7-II.12): the model conserves it to the second-order time-integration
    // error (1.2e-4 of E_k0 on the lattice start, 8e-6 on the packed one, VALIDATION.md);
    // shifting is not conservative, and what it adds is `ShiftingWork`, to first order in the
    // shift per step (1.3e-3 left).
    assert!(
        lattice.budget < 1e-3,
        "lattice energy budget {}",
        lattice.budget
    );
    assert!(
        packed.budget < 1e-4,
        "packed energy budget {}",
        packed.budget
    );
    assert!(
        shifted.shift_work > 0.05,
        "shift work {}",
        shifted.shift_work
    );
    assert!(
        shifted.budget < 5e-3,
        "shifted energy budget {}",
        shifted.budget
    );
    // And it converges at the expected order. At fixed h/dx the error has a first-order
    // part (the zeroth-order error of SPH sums on disordered particles, Quinlan et al. 2006)
    // and second-order ones (kernel smoothing ~ h^2, the time integration ~ dt^2 with dt ~ dx):
    // the order fitted over nx 25, 35, 50 lies between 1 and 2 where both converge. Each
    // resolution has its own packing, whose randomness moves a local order by a few tenths
    // (VALIDATION.md: 1.64, 0.73, 0.93 over nx 25-200): the band is [0.7, 2.2].
    let l1: Vec<(f64, f64)> = [25, 35]
        .into_iter()
        .map(|nx| {
            let coarse = run(&TaylorGreen {
                nx,
                ..packed_scene.clone()
            });
            (nx as f64, coarse.l1)
        })
        .chain([(50.0, packed.l1)])
        .collect();
    let logs: Vec<(f64, f64)> = l1.iter().map(|&(nx, e)| (nx.ln(), e)).collect();
    let order = -log_slope(&logs);
    eprintln!("packed start, L1 over nx 25, 35, 50: {l1:?}: order {order:.2}");
    assert!((0.7..=2.2).contains(&order), "order {order} from {l1:?}");
}

/// Consistent shifting (Sun et al. 2019) in place of the default's displacement: the same
/// delta-plus shift as a velocity, with the convective terms of that motion in the momentum
/// equation. At nx 50 (measured, VALIDATION.md): L1 0.0088, kinetic-energy decay rate within
/// 0.04% of exact (`2b`), and the energy budget closes once `ShiftingWork` counts the shift's
/// compression work and the terms' power (1.1e-5 E_k0 left, as the default's 1.3e-5). The
/// decay bound is the 1% target, which the paper-literal strength A = 2 misses (1.1%).
#[test]
fn consistent_shifting_keeps_the_decay_rate_and_the_energy_budget() {
    use ecsph::systems::shifting::ConsistentShifting;
    let scene = TaylorGreen {
        shifting: None,
        consistent: Some(ConsistentShifting {
            coefficient: 0.25,
            ..Default::default()
        }),
        ..TaylorGreen::default()
    };
    let mut sim = scene.build(None).unwrap();
    let d0 = sim.diagnostics().clone();
    let mut kinetic = Vec::new();
    let mut budget: f64 = 0.0;
    for k in 1..=10 {
        sim.run_until(0.05 * k as f64).unwrap();
        let d = sim.diagnostics().clone();
        kinetic.push((sim.clock().time, d.kinetic));
        let work = sim.world().resource::<ShiftingWork>().total();
        budget = budget.max((d.total - d0.total - work).abs() / d0.kinetic);
    }
    let l1 = scene.l1_error(&mut sim);
    let decay = log_slope(&kinetic) / (2.0 * scene.decay_rate());
    eprintln!(
        "nx = 50, consistent shifting: L1 {l1:.4}, decay E_k / exact {decay:.4}, budget {budget:.2e}"
    );
    assert!(l1 <= 0.012, "L1 {l1}");
    assert!(
        (decay - 1.0).abs() < 0.01,
        "kinetic-energy decay / exact {decay}"
    );
    assert!(budget < 1e-4, "energy budget {budget}");
}

/// The smoother Wendland C4 kernel at a larger h/dx (2.5, ~80 neighbours) in the default
/// configuration (packed start, shifting A = 0.25): as accurate as the default Wendland C2 at
/// h/dx 2 at nx 50 (measured L1 0.0088 against 0.0090; at nx 100 0.0039 against 0.0049,
/// VALIDATION.md), the same energy budget, and a max-speed decay within the default's 10% of
/// the exact rate (measured -0.766 against -0.790).
#[test]
fn wendland_c4_at_h_over_dx_2_5_keeps_the_default_accuracy() {
    let scene = TaylorGreen {
        kernel: ecsph::kernel::KernelKind::WendlandC4,
        h_over_dx: 2.5,
        ..TaylorGreen::default()
    };
    let c4 = run(&scene);
    let b = scene.decay_rate();
    eprintln!(
        "nx = 50, Wendland C4 h/dx 2.5: L1 {:.4}, decay fit {:.4} (exact {b:.4}), budget {:.2e}",
        c4.l1, c4.decay, c4.budget
    );
    assert!(c4.l1 <= 0.012, "C4 L1 {}", c4.l1);
    assert!(c4.budget < 1e-4, "C4 energy budget {}", c4.budget);
    assert!(
        (c4.decay / b - 1.0).abs() < 0.1,
        "decay fit {} vs {b}",
        c4.decay
    );
}

/// The 3D Taylor-Green vortex at Re = 1600, coarse (16^3, to t = 1, the laminar start): the
/// model's viscous dissipation at the start is the analytic `nu <|grad u|^2> = 0.75 nu` within
/// 10% (a resolution error of order `(k h)^2 / 10` = 3.5% at `k h = 0.59`; measured -5.5%, and
/// -1.7% at 32^3), the kinetic energy only falls, and kinetic + internal energy stays constant
/// to 1e-5 E(0) (the time integration's error; measured 1e-6), with and without particle
/// shifting once its recorded work is counted.
#[test]
fn taylor_green_3d_starts_with_the_analytic_dissipation_and_keeps_the_energy_budget() {
    use ecsph::systems::shifting::ParticleShifting;
    use ecsph::validation::taylor_green_3d::{TaylorGreen3d, total_mass};
    for shifting in [
        None,
        Some(ParticleShifting {
            coefficient: 0.25,
            ..Default::default()
        }),
    ] {
        let scene = TaylorGreen3d {
            n: 16,
            relax_iterations: 50,
            shifting,
            ..Default::default()
        };
        let mut sim = scene.build(None).unwrap();
        let mass = total_mass(&mut sim);
        let d0 = sim.diagnostics().clone();
        let e0 = d0.kinetic / mass;
        let eps0 = d0.dissipation / mass;
        let exact = 0.75 / scene.re;
        assert!(
            (eps0 / exact - 1.0).abs() < 0.1,
            "Phi_D / M = {eps0:.4e}, 0.75 nu = {exact:.4e}"
        );
        let mut last = e0;
        for k in 1..=4 {
            sim.run_until(0.25 * k as f64).unwrap();
            let d = sim.diagnostics().clone();
            let e = d.kinetic / mass;
            assert!(
                e < last,
                "kinetic energy rose at t = {}: {e} > {last}",
                0.25 * k as f64
            );
            last = e;
            let shift = sim
                .world()
                .get_resource::<ShiftingWork>()
                .map_or(0.0, |w| w.total());
            let drift = (d.total - d0.total - shift) / mass;
            assert!(
                drift.abs() < 1e-5 * e0,
                "t = {}: budget off by {drift:.3e}",
                d.time
            );
        }
    }
}
