//! Stopping a run cleanly: on SIGINT / SIGTERM, or when anything else asks.
//!
//! A [`StopRequest`] is a resource holding a shared flag. [`Simulation::step`] checks it after
//! each step: once it is set, the step that was running completes, the output is finished (a
//! final snapshot and every diagnostics row, as [`Simulation::finish`]) and `step` returns
//! [`SphError::Interrupted`], whose message names the snapshot to restart from. A run without
//! output stops the same way, with its state left in the World.
//!
//! [`StopRequest::on_signals`] sets the flag from SIGINT and SIGTERM (Unix; through
//! `signal-hook`, which does nothing in the handler but store to an atomic). A second signal
//! of either kind while the first is pending exits the process at once (status 128 + signal),
//! for a user who does not want to wait for the step. [`StopRequest::new`] makes a flag that
//! only [`StopRequest::request`] sets: from another thread, a user's system, a test.
//!
//! ```
//! use ecsph::prelude::*;
//! let stop = StopRequest::new();
//! let mut sim = Simulation::<D2>::builder()
//!     .domain(Domain::periodic(DVec2::ZERO, DVec2::ONE))
//!     .kernel(KernelKind::WendlandC2, 0.1)
//!     .eos(WeaklyCompressible::linear(1.0, 10.0))
//!     .stop_on(stop.clone())
//!     .build()?;
//! sim.spawn_fluid(&ecsph::scene::fluid_block::<D2>(DVec2::ZERO, DVec2::ONE, 0.05), 0.05, |_| DVec2::ZERO);
//! sim.calibrate_masses(1.0)?;
//! sim.run_steps(2)?;
//! stop.request();
//! let err = sim.run_steps(100).unwrap_err();
//! assert!(matches!(err, SphError::Interrupted { step: 3, .. }));
//! # Ok::<(), SphError>(())
//! ```
//!
//! [`Simulation::step`]: crate::simulation::Simulation::step
//! [`Simulation::finish`]: crate::simulation::Simulation::finish
//! [`SphError::Interrupted`]: crate::error::SphError::Interrupted

use crate::error::{SphError, SphResult};
use bevy_ecs::prelude::*;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// Why a run was asked to stop.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum StopReason {
    /// A signal (its number: 2 for SIGINT, 15 for SIGTERM).
    Signal(i32),
    /// [`StopRequest::request`].
    Requested,
}

impl StopReason {
    /// `"SIGINT"`, `"SIGTERM"`, `"signal <n>"` or `"a stop request"`.
    pub fn describe(self) -> String {
        match self {
            StopReason::Signal(2) => "SIGINT".into(),
            StopReason::Signal(15) => "SIGTERM".into(),
            StopReason::Signal(n) => format!("signal {n}"),
            StopReason::Requested => "a stop request".into(),
        }
    }

    /// The conventional exit status of a process stopped this way: 128 + the signal number
    /// for a signal (130 for SIGINT, 143 for SIGTERM), 1 otherwise.
    pub fn exit_status(self) -> u8 {
        match self {
            StopReason::Signal(n) if (1..128).contains(&n) => 128 + n as u8,
            _ => 1,
        }
    }
}

/// A shared flag asking the run to stop after the current step (see the [module](self)).
/// Clones share the flag. Once set it stays set (every further step stops again) until
/// [`clear`](Self::clear).
#[derive(Resource, Clone, Debug, Default)]
pub struct StopRequest {
    requested: Arc<AtomicBool>,
    /// The signal number, 0 for a programmatic request.
    signal: Arc<AtomicUsize>,
}

impl StopRequest {
    /// A flag that only [`request`](Self::request) sets.
    pub fn new() -> Self {
        Self::default()
    }

    /// The process-wide flag set by SIGINT and SIGTERM, its handlers installed on first use
    /// (later calls return the same flag, so building many simulations installs no more
    /// handlers). Every simulation holding it stops after its current step.
    ///
    /// Errors with [`SphError::Io`] if the handlers cannot be installed (or on a platform
    /// without Unix signals).
    pub fn on_signals() -> SphResult<Self> {
        static GLOBAL: std::sync::OnceLock<Result<StopRequest, String>> =
            std::sync::OnceLock::new();
        GLOBAL
            .get_or_init(install)
            .clone()
            .map_err(|message| SphError::Io {
                operation: "installing signal handlers",
                path: "SIGINT, SIGTERM".into(),
                message,
            })
    }

    /// Asks the run to stop after its current step. Safe from any thread.
    pub fn request(&self) {
        self.signal.store(0, Ordering::SeqCst);
        self.requested.store(true, Ordering::SeqCst);
    }

    /// Why a stop is pending, if one is.
    pub fn pending(&self) -> Option<StopReason> {
        self.requested
            .load(Ordering::SeqCst)
            .then(|| match self.signal.load(Ordering::SeqCst) {
                0 => StopReason::Requested,
                n => StopReason::Signal(n as i32),
            })
    }

    /// Withdraws a pending stop, so that stepping can go on.
    pub fn clear(&self) {
        self.requested.store(false, Ordering::SeqCst);
        self.signal.store(0, Ordering::SeqCst);
    }
}

#[cfg(unix)]
fn install() -> Result<StopRequest, String> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    use signal_hook::flag;
    let stop = StopRequest::new();
    for sig in [SIGINT, SIGTERM] {
        // Handlers run in registration order: the shutdown fires only if a stop is already
        // pending (a second signal), then the flag is set.
        let status = 128 + sig;
        flag::register_conditional_shutdown(sig, status, Arc::clone(&stop.requested))
            .map_err(|e| e.to_string())?;
        flag::register_usize(sig, Arc::clone(&stop.signal), sig as usize)
            .map_err(|e| e.to_string())?;
        flag::register(sig, Arc::clone(&stop.requested)).map_err(|e| e.to_string())?;
    }
    Ok(stop)
}

#[cfg(not(unix))]
fn install() -> Result<StopRequest, String> {
    Err("signals are handled on Unix only; use StopRequest::new() and request()".into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn request_is_sticky_until_cleared_and_clones_share_it() {
        let a = StopRequest::new();
        let b = a.clone();
        assert_eq!(a.pending(), None);
        b.request();
        assert_eq!(a.pending(), Some(StopReason::Requested));
        assert_eq!(a.pending(), Some(StopReason::Requested));
        a.clear();
        assert_eq!(b.pending(), None);
    }

    #[test]
    fn reasons_name_the_signal_and_the_exit_status() {
        assert_eq!(StopReason::Signal(2).describe(), "SIGINT");
        assert_eq!(StopReason::Signal(15).exit_status(), 143);
        assert_eq!(StopReason::Signal(2).exit_status(), 130);
        assert_eq!(StopReason::Requested.exit_status(), 1);
        assert_eq!(StopReason::Signal(300).exit_status(), 1);
    }
}
