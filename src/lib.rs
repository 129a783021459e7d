#![doc = include_str!("../README.md")]

pub mod builder;
pub mod clock;
pub mod columns;
pub mod components;
pub mod dim;
pub mod distributed;
pub mod domain;

pub mod error;
pub mod kernel;
pub mod math;
pub mod neighbours;
pub mod output;
#[cfg(feature = "validation")]
pub mod plain;
pub mod plugin;
pub mod scene;
pub mod schedule;
pub mod schemes;
pub mod simd;
pub mod simulation;
pub mod state;
pub mod stop;
pub mod testing;
#[cfg(feature = "validation")]
pub mod validation;

#[path = "../systems/mod.rs"]
pub mod systems;

/// The guides under `docs/`, as crate documentation (their examples are doc-tests).
pub mod guide {
    #[doc = include_str!("../docs/model.md")]
    pub mod model {}
    #[doc = include_str!("../docs/output.md")]
    pub mod output {}
    #[doc = include_str!("../docs/running.md")]
    pub mod running {}
}

/// What the exported macros name; not part of the API.
#[doc(hidden)]
pub mod __private {
    pub use rayon;
}

/// Everything a scene, a user system or a user plugin usually needs.
pub mod prelude {
    pub use crate::builder::SimulationBuilder;
    pub use crate::clock::{Clock, DtLimit};
    pub use crate::components::*;
    pub use crate::dim::{D2, D3, Dim, Vector};
    pub use crate::distributed::{Communicator, Ranks, ThreadRanks};
    pub use crate::domain::Domain;
    pub use crate::error::{SphError, SphResult};
    pub use crate::kernel::{Kernel, KernelEval, KernelKind, SmoothingKernel};
    pub use crate::neighbours::NeighbourList;
    pub use crate::neighbours::{HalfPairLoops, NeighbourSkin, find_neighbours};
    pub use crate::output::write_output;
    pub use crate::output::{
        Codec, Every, OnExisting, OutputConfig, ParticleColumns, RunMetadata, VtkFormat,
    };
    pub use crate::plugin::{Family, PairLists, Scene, SphPlugin, SphScheme};
    pub use crate::schedule::{RunStatus, healthy};
    pub use crate::schedule::{SphStep, SphSystems};
    pub use crate::schemes::Colagrossi2017;
    pub use crate::simulation::{RefreshAfter, Simulation};
    pub use crate::stop::{StopReason, StopRequest};
    pub use crate::systems::body_force::BodyForce;
    pub use crate::systems::body_force::body_force;
    pub use crate::systems::checks::EnergyInvariant;
    pub use crate::systems::checks::StabilityChecks;
    pub use crate::systems::decomposition::{DomainDecomposition, Partitioning};
    pub use crate::systems::density::DensityForm;
    pub use crate::systems::density::antuono2010::Antuono2010;
    pub use crate::systems::density::molteni_colagrossi2009::ContinuityDensity;
    pub use crate::systems::density::summation_density;
    pub use crate::systems::diagnostics::diagnostics;
    pub use crate::systems::diagnostics::{Diagnostics, DiagnosticsLog, ExternalWork};
    pub use crate::systems::dissipation::Viscosity;
    pub use crate::systems::dissipation::fused::{SeparatePairLoops, pressure_and_dissipation};
    pub use crate::systems::dissipation::{
        DissipationModel, DissipationPlugin, EspanolRevenga2003, FourthMomentCorrected,
        FourthMomentCorrection, MonaghanClearyGingold, Morris1997, PaperDissipation,
        RecordViscousForce, dissipation,
    };
    pub use crate::systems::entropy::EntropyForm;
    pub use crate::systems::entropy::entropy_rate;
    pub use crate::systems::eos::{
        Eos, EquationOfState, IdealGas, Mechanical, ThermoState, WeaklyCompressible,
    };
    pub use crate::systems::eos::{EosPlugin, EosSummary, equation_of_state};
    pub use crate::systems::integrate::{kick, kick_drift};
    pub use crate::systems::pressure::{
        BonetLok1999, PressureForce, clear_forces, corrected_pressure_force, pressure_force,
    };
    pub use crate::systems::shifting::{
        ConsistentShifting, ParticleShifting, ShiftingWork, TransportVelocity,
    };
    pub use crate::systems::stop::StopOnSignals;
    pub use crate::systems::timestep::time_step;
    pub use crate::systems::timestep::{PluginStepLimits, TimeStepping};
    pub use crate::systems::walls::motion::{
        HarmonicRotation, HarmonicTranslation, PrescribedMotion, RigidState, SteadyRotation,
        WallMotion,
    };
    pub use crate::systems::walls::penetration::{WallPenetration, WallPenetrationCount};
    pub use crate::systems::walls::work::WallWork;
    pub use crate::systems::walls::{WallBoundary, WallSlip};
    #[cfg(feature = "validation")]
    pub use crate::validation::SceneBuild;
    pub use bevy_ecs::prelude::*;
    pub use glam::{DVec2, DVec3};
}

/// Arrow's arrays and schema, for reading snapshots back in Rust
/// ([`output::restart::read_snapshot`]) without a dependency of one's own.
pub use arrow_array;
/// Arrow's schema types (fields, data types, field metadata).
pub use arrow_schema;
/// The ECS this crate is built on, re-exported so that one dependency is enough (systems,
/// queries and resources of a user's own crate use it as `ecsph::bevy_ecs`).
pub use bevy_ecs;
/// The vector types of positions and velocities.
pub use glam;
