//! The step schedule: the [`SphSystems`] sets in the algorithm's order, and how systems are
//! placed in them.
//!
//! One run of the [`SphStep`] schedule advances one time step. Its sets are chained in the
//! algorithm's order; a user system placed in a set runs at that point of every step, exactly
//! like a built-in one. Inside a set, systems run in the order they were added (each
//! [`Simulation::add_systems`](crate::simulation::Simulation::add_systems) call gets its own
//! [`Slot`], ordered after the previous one), so that several systems may accumulate into the
//! same component (pressure, viscous, body and user forces into `Force`) deterministically and
//! without an ambiguity. Ambiguity detection is on: two systems with conflicting data access
//! and no order between them are a build error, not a race.

use crate::clock::Clock;
use crate::error::SphError;
use bevy_ecs::prelude::*;
use bevy_ecs::schedule::{LogLevel, ScheduleBuildSettings, ScheduleLabel, SingleThreadedExecutor};

/// The schedule that advances one step.
#[derive(ScheduleLabel, Clone, Debug, PartialEq, Eq, Hash)]
pub struct SphStep;

/// The stages of a step, in order. Every built-in system lives in one of them.
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SphSystems {
    /// First half kick, drift and prediction (skipped before the first force evaluation).
    Drift,
    /// Prescribed motion: wall bodies placed, with their velocity and acceleration, at the
    /// time of the drifted positions (also before the first force evaluation).
    Kinematics,
    /// Distributed runs: particles that left this rank's subdomain move to their owner, and
    /// the halo's ghost copies of the neighbouring ranks' particles arrive, all at the drifted
    /// state ([`systems::decomposition`](crate::systems::decomposition)). Empty on one
    /// process.
    Exchange,
    /// Cell list and neighbour pairs.
    Neighbours,
    /// Summation density and volume (II.13, II.16).
    Density,
    /// Pressure and temperature from the equation of state (II.3, II.4).
    Eos,
    /// Wall pressure and no-slip velocity extrapolated from the fluid (scenes with walls).
    Walls,
    /// Pressure force (II.19); opens the force accumulator.
    Pressure,
    /// Dissipative force (II.43 / II.46 / III.55).
    Dissipation,
    /// Body forces and any user force.
    BodyForces,
    /// Entropy rate (II.12).
    Entropy,
    /// Closing half kick (skipped before the first force evaluation).
    Kick,
    /// Opt-in particle shifting (skipped before the first force evaluation).
    Shifting,
    /// Next time step and the non-finite check.
    Timestep,
    /// Whole-system diagnostics.
    Diagnostics,
    /// Output and probes.
    Output,
}

impl SphSystems {
    /// The set's name, for messages.
    pub fn name(self) -> &'static str {
        match self {
            SphSystems::Drift => "Drift",
            SphSystems::Kinematics => "Kinematics",
            SphSystems::Exchange => "Exchange",
            SphSystems::Neighbours => "Neighbours",
            SphSystems::Density => "Density",
            SphSystems::Eos => "Eos",
            SphSystems::Walls => "Walls",
            SphSystems::Pressure => "Pressure",
            SphSystems::Dissipation => "Dissipation",
            SphSystems::BodyForces => "BodyForces",
            SphSystems::Entropy => "Entropy",
            SphSystems::Kick => "Kick",
            SphSystems::Shifting => "Shifting",
            SphSystems::Timestep => "Timestep",
            SphSystems::Diagnostics => "Diagnostics",
            SphSystems::Output => "Output",
        }
    }

    /// Every set, in order.
    pub const ALL: [SphSystems; 16] = [
        SphSystems::Drift,
        SphSystems::Kinematics,
        SphSystems::Exchange,
        SphSystems::Neighbours,
        SphSystems::Density,
        SphSystems::Eos,
        SphSystems::Walls,
        SphSystems::Pressure,
        SphSystems::Dissipation,
        SphSystems::BodyForces,
        SphSystems::Entropy,
        SphSystems::Kick,
        SphSystems::Shifting,
        SphSystems::Timestep,
        SphSystems::Diagnostics,
        SphSystems::Output,
    ];
}

/// One addition of systems to a set: the `k`-th [`Simulation::add_systems`] call into that
/// set. Slots of a set run in the order of `k`.
///
/// [`Simulation::add_systems`]: crate::simulation::Simulation::add_systems
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Slot(pub SphSystems, pub u32);

thread_local! {
    /// The span of the set being run. The executor is single-threaded, so the span entered
    /// before a set's first system is the one current while its systems run.
    static SET_SPAN: std::cell::RefCell<Option<tracing::span::EnteredSpan>> =
        const { std::cell::RefCell::new(None) };
}

/// Where a set's tracing span is entered and left: around the set, outside it.
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
enum SetSpan {
    Enter(SphSystems),
    Exit(SphSystems),
}

fn enter_set_span(set: SphSystems) -> impl FnMut() {
    move || {
        SET_SPAN.with(|s| {
            let mut s = s.borrow_mut();
            s.take();
            *s = Some(tracing::debug_span!("set", set = set.name()).entered());
        })
    }
}

fn exit_set_span() {
    SET_SPAN.with(|s| drop(s.borrow_mut().take()));
}

/// Whether a system name is one of the span markers above (not a step of the algorithm).
pub(crate) fn is_span_marker(name: &str) -> bool {
    name.starts_with("ecsph::schedule::enter_set_span") || name == "ecsph::schedule::exit_set_span"
}

/// Run condition: forces have been evaluated once, so the integrator may kick.
fn clock_ready(clock: Res<Clock>) -> bool {
    clock.ready
}

/// An empty step schedule: the sets chained in order, each skipped once a system of the step
/// has failed, the integrator's sets skipped before the first force evaluation, a
/// single-threaded executor (rayon runs inside the pair systems; bevy's own task pool would
/// compete for the cores) and ambiguity detection as an error.
pub fn step_schedule() -> Schedule {
    let mut schedule = Schedule::new(SphStep);
    schedule.set_executor(SingleThreadedExecutor::new());
    schedule.set_build_settings(ScheduleBuildSettings {
        ambiguity_detection: LogLevel::Error,
        ..Default::default()
    });
    for pair in SphSystems::ALL.windows(2) {
        schedule.configure_sets(pair[0].before(pair[1]));
        schedule.configure_sets(SetSpan::Exit(pair[0]).before(SetSpan::Enter(pair[1])));
    }
    // A `set` span around each set (`RUST_LOG=ecsph=debug`); a level check when nobody listens.
    for set in SphSystems::ALL {
        schedule.configure_sets(SetSpan::Enter(set).before(set));
        schedule.configure_sets(SetSpan::Exit(set).after(set));
        schedule.add_systems(enter_set_span(set).in_set(SetSpan::Enter(set)));
        schedule.add_systems(exit_set_span.in_set(SetSpan::Exit(set)));
    }
    for set in SphSystems::ALL {
        schedule.configure_sets(set.run_if(healthy));
    }
    schedule.configure_sets(
        (SphSystems::Drift, SphSystems::Kick, SphSystems::Shifting).run_if(clock_ready),
    );
    schedule
}

thread_local! {
    /// Errors bevy reported for systems of a schedule run on this thread (a missing resource,
    /// a panic in a user system): collected here so that `step` returns them as
    /// [`SphError::System`](crate::error::SphError::System) instead of aborting the program.
    /// The step schedule's executor is single-threaded, so its systems report on the thread
    /// that runs it.
    static SYSTEM_ERRORS: std::cell::RefCell<Vec<String>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// bevy's fallback error handler for the step's systems: records the error for
/// [`take_system_errors`].
pub(crate) fn record_system_error(
    error: bevy_ecs::error::BevyError,
    ctx: bevy_ecs::error::ErrorContext,
) {
    let message = format!("{} `{}`: {}", ctx.kind(), ctx.name(), error);
    SYSTEM_ERRORS.with(|e| e.borrow_mut().push(message));
}

/// The system errors recorded on this thread since the last call, joined.
pub(crate) fn take_system_errors() -> Option<String> {
    SYSTEM_ERRORS.with(|e| {
        let mut e = e.borrow_mut();
        if e.is_empty() {
            None
        } else {
            Some(std::mem::take(&mut *e).join("; "))
        }
    })
}

/// The first error a system hit this step; later sets are skipped once it is set.
#[derive(Resource, Clone, Debug, Default)]
pub struct RunStatus {
    /// The error, if any.
    pub error: Option<SphError>,
}

impl RunStatus {
    /// Records `e` unless an earlier error is already recorded.
    pub fn fail(&mut self, e: SphError) {
        if self.error.is_none() {
            self.error = Some(e);
        }
    }
}

/// Run condition: no system has failed this step.
pub fn healthy(status: Res<RunStatus>) -> bool {
    status.error.is_none()
}
