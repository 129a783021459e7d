//! Typed errors: every way a scene or a run can be wrong, naming the step, the particle and
//! the quantity.

use thiserror::Error;

/// What went wrong in a scene or a run.
#[derive(Error, Debug, Clone, PartialEq)]
pub enum SphError {
    /// A parameter is out of its valid range.
    #[error("invalid parameter `{name}` = {value}: {reason}")]
    InvalidParameter {
        /// The parameter's name.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What it must satisfy.
        reason: &'static str,
    },
    /// A particle component holds an invalid value before the run.
    #[error("particle {id}: `{quantity}` = {value} is invalid: {reason}")]
    InvalidParticle {
        /// Particle id.
        id: u64,
        /// Which component.
        quantity: &'static str,
        /// Its value.
        value: f64,
        /// What it must satisfy.
        reason: &'static str,
    },
    /// The scene has no fluid particles.
    #[error("the scene has no fluid particles")]
    EmptyScene,
    /// A particle left a non-periodic domain.
    #[error(
        "step {step}, t = {time:.6e} s: particle {id} at {position:?} is outside the domain \
         [{lower:?}, {upper:?}]"
    )]
    OutsideDomain {
        /// Step.
        step: u64,
        /// Simulated time (s).
        time: f64,
        /// Particle id.
        id: u64,
        /// Its position (m).
        position: Vec<f64>,
        /// Domain lower corner (m).
        lower: Vec<f64>,
        /// Domain upper corner (m).
        upper: Vec<f64>,
    },
    /// A state quantity became NaN or infinite.
    #[error(
        "step {step}, t = {time:.6e} s: non-finite `{quantity}` for particle {id} at \
         {position:?} (found by {stage}); likely cause: {cause}"
    )]
    NonFinite {
        /// Step.
        step: u64,
        /// Simulated time (s).
        time: f64,
        /// Particle id.
        id: u64,
        /// Its position (m).
        position: Vec<f64>,
        /// Which quantity.
        quantity: &'static str,
        /// The system set that found it.
        stage: &'static str,
        /// The most likely cause, from the step's own stability limits.
        cause: String,
    },
    /// A run left its stability envelope ([`StabilityChecks`](crate::systems::checks::StabilityChecks)).
    #[error(
        "step {step}, t = {time:.6e} s: {quantity} = {value:.6e} {where_} is outside its allowed \
         range (found by {stage}); likely cause: {cause}",
        where_ = location(*.id, .position)
    )]
    Unstable {
        /// Step.
        step: u64,
        /// Simulated time (s).
        time: f64,
        /// The system set that found it.
        stage: &'static str,
        /// Particle id (`None` for a whole-system quantity).
        id: Option<u64>,
        /// Its position (m), empty for a whole-system quantity.
        position: Vec<f64>,
        /// Which quantity.
        quantity: &'static str,
        /// Its value.
        value: f64,
        /// The most likely cause.
        cause: String,
    },
    /// Fluid particles entered a wall (with the default
    /// [`WallPenetration::Error`](crate::systems::walls::penetration::WallPenetration)).
    #[error(
        "step {step}, t = {time:.6e} s: {count} fluid particle(s) inside walls, the first \
         (by id) particle {id} at {position:?} in the cell of wall particle {wall_id} at \
         {wall_position:?}; likely cause: the fluid reached the wall faster than its pressure \
         pushes back (raise c0 or lower the CFL number), or the wall is thinner than the kernel \
         support (scene::wall_layers_for); {}",
        if *no_way_out {
            "it is too deep for a way out within the kernel support (WallPenetration::PushOut \
             could not place it)"
        } else {
            "WallBoundary { penetration: WallPenetration::PushOut, .. } puts such particles \
             back on the surface and counts them instead"
        }
    )]
    WallPenetration {
        /// Step.
        step: u64,
        /// Simulated time (s).
        time: f64,
        /// Fluid particles inside walls.
        count: u64,
        /// The first of them by id.
        id: u64,
        /// Its position (m).
        position: Vec<f64>,
        /// The wall particle whose cell holds it.
        wall_id: u64,
        /// That wall particle's position (m).
        wall_position: Vec<f64>,
        /// With `PushOut`: the particle had no way out within reach.
        no_way_out: bool,
    },
    /// Two particles occupy the same position: the direction of their pair force is
    /// undefined.
    #[error(
        "step {step}, t = {time:.6e} s: particles {a} and {b} are both at {position:?}; \
         remove one or perturb them"
    )]
    CoincidentParticles {
        /// Step.
        step: u64,
        /// Simulated time (s).
        time: f64,
        /// One particle id.
        a: u64,
        /// The other.
        b: u64,
        /// Their position (m).
        position: Vec<f64>,
    },
    /// The kernel support does not fit the periodic box.
    #[error(
        "the kernel support radius {radius} m exceeds half the periodic box length {length} m \
         along axis {axis}: a particle would interact with two images of a neighbour"
    )]
    SupportTooLarge {
        /// Support radius (m).
        radius: f64,
        /// Box length (m).
        length: f64,
        /// Axis (0 = x).
        axis: usize,
    },
    /// Two plugins of a scene that cannot run together (one cannot read the neighbour list
    /// the other makes, for instance).
    #[error("{plugin} cannot run with {other}: {reason}")]
    Incompatible {
        /// The plugin that refuses.
        plugin: &'static str,
        /// The plugin it refuses.
        other: &'static str,
        /// Why, and what would work.
        reason: String,
    },
    /// The schedule could not be built (for example an ambiguity between systems).
    #[error("the schedule could not be built: {0}")]
    Schedule(String),
    /// A system could not run (for example a resource it needs is missing).
    #[error("a system could not run: {0}")]
    System(String),
    /// The output directory already holds another run's tables.
    #[error(
        "output directory {path} already holds Parquet tables of another run; choose another \
         directory, or OnExisting::Overwrite / OnExisting::Append explicitly"
    )]
    OutputExists {
        /// The directory.
        path: String,
    },
    /// A file the run is about to write already exists: appending never overwrites.
    #[error(
        "{path} already exists: OnExisting::Append adds to a run's tables (continuing it after \
         Simulation::restart_from one of its snapshots) and never overwrites a file; a run that \
         starts again from this step needs another directory or OnExisting::Overwrite"
    )]
    OutputFileExists {
        /// The file.
        path: String,
    },
    /// A file-system operation failed (unwritable path, disk full, ...).
    #[error("{operation} {path}: {message}")]
    Io {
        /// What was being done.
        operation: &'static str,
        /// The path.
        path: String,
        /// The operating system's message.
        message: String,
    },
    /// Parquet or Arrow could not encode or decode a table.
    #[error("parquet {path}: {message}")]
    Parquet {
        /// The file.
        path: String,
        /// The library's message.
        message: String,
    },
    /// The run was asked to stop ([`StopRequest`](crate::stop::StopRequest)): the step
    /// completed and the output was finished.
    #[error(
        "stopped by {reason} after step {step} (t = {time:.6e} s); {}",
        match snapshot {
            Some(p) => format!("its final snapshot is {p}: continue with Simulation::restart_from(that file) and OnExisting::Append"),
            None => "the run has no output: its state is in the World only".into(),
        }
    )]
    Interrupted {
        /// What asked (`"SIGINT"`, `"SIGTERM"`, `"a stop request"`; in a distributed run
        /// followed by `" on rank R of N"`, the lowest rank that was asked).
        reason: String,
        /// The process exit status conventional for it (130 for SIGINT, 143 for SIGTERM).
        exit_status: u8,
        /// The last completed step.
        step: u64,
        /// Simulated time after it (s).
        time: f64,
        /// The snapshot of that step, for a run with output.
        snapshot: Option<String>,
    },
    /// Another rank of a distributed run failed ([`crate::distributed`]): this rank stopped at
    /// the same step, cleanly.
    #[error("rank {rank} of {size} failed: {message}")]
    OnRank {
        /// The rank that failed (the lowest, if several did).
        rank: usize,
        /// Ranks in the run.
        size: usize,
        /// Its error.
        message: String,
    },
    /// A scene needs more memory per rank than the run's budget allows
    /// ([`DomainDecomposition::memory_budget`](crate::systems::decomposition::DomainDecomposition::memory_budget)),
    /// found before its particles are allocated.
    #[error(
        "the scene's {particles} particles need about {needed} bytes per rank on {ranks} \
         rank(s) (owned and halo, {bytes_per_particle} B per particle), above the budget of \
         {budget} bytes: {advice}"
    )]
    MemoryBudget {
        /// Particles of the whole scene.
        particles: usize,
        /// Ranks of the run.
        ranks: usize,
        /// The estimate for the largest rank (bytes).
        needed: u64,
        /// The budget per rank (bytes).
        budget: u64,
        /// The estimate's bytes per particle.
        bytes_per_particle: f64,
        /// Fewest ranks on which the estimate fits (`None`: the halo of a part alone exceeds
        /// the budget at any rank count).
        ranks_needed: Option<usize>,
        /// What to do, in words.
        advice: String,
    },
    /// A snapshot does not fit the simulation it is loaded into.
    #[error("cannot restart from {path}: {reason}")]
    Restart {
        /// The file.
        path: String,
        /// What does not match.
        reason: String,
    },
}

impl SphError {
    /// An [`SphError::Io`] from an `std::io::Error`.
    pub fn io(operation: &'static str, path: &std::path::Path, e: std::io::Error) -> Self {
        SphError::Io {
            operation,
            path: path.display().to_string(),
            message: e.to_string(),
        }
    }

    /// An [`SphError::Parquet`] from any library error.
    pub fn parquet(path: &std::path::Path, e: impl std::fmt::Display) -> Self {
        SphError::Parquet {
            path: path.display().to_string(),
            message: e.to_string(),
        }
    }
}

fn location(id: Option<u64>, position: &[f64]) -> String {
    match id {
        Some(id) => format!("for particle {id} at {position:?}"),
        None => "for the whole system".into(),
    }
}

/// `Result` with [`SphError`].
pub type SphResult<T> = Result<T, SphError>;

/// `Ok` if `value` is finite and `>= 0`, else [`SphError::InvalidParameter`] naming it:
/// how a plugin's [`build`](crate::plugin::SphPlugin::build) checks a coefficient, a
/// viscosity or a pressure that may be zero.
///
/// ```
/// use ecsph::error::{SphError, require_non_negative};
/// assert!(require_non_negative("delta", 0.0).is_ok());
/// let err = require_non_negative("delta", -0.1).unwrap_err();
/// assert!(matches!(err, SphError::InvalidParameter { name: "delta", .. }));
/// ```
pub fn require_non_negative(name: &'static str, value: f64) -> SphResult<()> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(SphError::InvalidParameter {
            name,
            value,
            reason: "must be finite and >= 0",
        })
    }
}

/// `Ok` if `value` is finite and positive, else [`SphError::InvalidParameter`] naming it.
pub fn require_positive(name: &'static str, value: f64) -> SphResult<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(SphError::InvalidParameter {
            name,
            value,
            reason: "must be finite and positive",
        })
    }
}
