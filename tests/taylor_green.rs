//! Taylor-Green vortex, Re = 100, t = 0.5: the plain model is inaccurate
//! (particle disorder without background pressure), particle shifting fixes it.

use ecsph::systems::shifting::ParticleShifting;
use ecsph::validation::taylor_green::{TaylorGreen, log_slope};

/// `(L1 at t = 0.5, fitted decay rate of max |u|)`.
fn run(scene: &TaylorGreen) -> (f64, f64) {
    let mut sim = scene.build(None).unwrap();
    let mut samples = Vec::new();
    for k in 1..=10 {
        sim.run_until(0.05 * k as f64).unwrap();
        samples.push((sim.clock().time, sim.diagnostics().max_speed));
    }
    (scene.l1_error(&mut sim), log_slope(&samples))
}

#[test]
fn shifting_reaches_the_accuracy_target_where_the_plain_model_fails() {
    let plain = TaylorGreen {
        nx: 50,
        ..Default::default()
    };
    let (l1_plain, _) = run(&plain);
    let shifted = TaylorGreen {
        shifting: Some(ParticleShifting {
            coefficient: 12.0,
            ..Default::default()
        }),
        ..plain.clone()
    };
    let (l1, decay) = run(&shifted);
    let b = shifted.decay_rate();
    eprintln!(
        "nx = 50: L1 plain {l1_plain:.4}, shifted {l1:.4}; decay fit {decay:.4} (exact {b:.4})"
    );
    // The plain model's L1 is 0.34 here (VALIDATION.md).
    assert!(l1_plain > 0.2, "plain L1 {l1_plain}");
    // The validation target (PySPH's best scheme on this machine: 0.061).
    assert!(l1 <= 0.03, "shifted L1 {l1}");
    assert!((decay / b - 1.0).abs() < 0.1, "decay fit {decay} vs {b}");
    // And it converges: coarser is worse.
    let (l1_25, _) = run(&TaylorGreen { nx: 25, ..shifted });
    assert!(l1_25 > l1, "nx 25: {l1_25}, nx 50: {l1}");
}
