//! Taylor-Green vortex, Re = 100, t = 0.5: the plain model is inaccurate
//! (particle disorder without background pressure), particle shifting fixes it; with the
//! entropy equation the energy budget closes in both, once the shift's own work is counted.

use ecsph::systems::shifting::ShiftingWork;
use ecsph::validation::taylor_green::{TaylorGreen, log_slope};

struct Run {
    l1: f64,
    decay: f64,
    /// `max |E(t) - E(0) - W_shift(t)| / E_k(0)` over the printed times.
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
fn shifting_reaches_the_accuracy_target_where_the_plain_model_fails() {
    let plain = run(&TaylorGreen::plain());
    let scene = TaylorGreen::default();
    let shifted = run(&scene);
    let b = scene.decay_rate();
    eprintln!(
        "nx = 50: L1 plain {:.4}, shifted {:.4}; decay fit {:.4} (exact {b:.4}); energy budget plain {:.2e}, shifted {:.2e} (shift work {:.4} E_k0)",
        plain.l1, shifted.l1, shifted.decay, plain.budget, shifted.budget, shifted.shift_work
    );
    // The plain model's L1 is 0.34 here (VALIDATION.md).
    assert!(plain.l1 > 0.2, "plain L1 {}", plain.l1);
    // Measured 0.0283 (VALIDATION.md); PySPH's best scheme on this machine gets 0.061.
    assert!(shifted.l1 <= 0.03, "shifted L1 {}", shifted.l1);
    assert!(
        (shifted.decay / b - 1.0).abs() < 0.1,
        "decay fit {} vs {b}",
        shifted.decay
    );
    // Energy (II.7-II.12): the model conserves it to the second-order time-integration
    // error (1.2e-4 of E_k0 at this dt, VALIDATION.md); shifting is not conservative, and
    // what it adds is `ShiftingWork`, to first order in the shift per step (1.3e-3 left).
    assert!(plain.budget < 1e-3, "plain energy budget {}", plain.budget);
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
    // And it converges: coarser is worse.
    let coarse = run(&TaylorGreen { nx: 25, ..scene });
    assert!(
        coarse.l1 > shifted.l1,
        "nx 25: {}, nx 50: {}",
        coarse.l1,
        shifted.l1
    );
}
