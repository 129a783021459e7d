//! One step's whole-system diagnostics and the bounded log of the recent steps.

use crate::clock::DtLimit;
use bevy_ecs::prelude::*;
use glam::DVec3;

/// Whole-system diagnostics of one step (SI units; 2D extensive quantities per metre of
/// depth).
#[derive(Resource, Clone, Debug, Default, PartialEq)]
pub struct Diagnostics {
    /// Step.
    pub step: u64,
    /// Time (s).
    pub time: f64,
    /// The next step (s).
    pub dt: f64,
    /// Which limit set it.
    pub dt_limit: DtLimit,
    /// Kinetic energy `sum m u^2 / 2` (J).
    pub kinetic: f64,
    /// Internal energy relative to the equation of state's reference state,
    /// `sum m (e(rho, s) - e_ref)` (J), `e_ref` =
    /// [`reference_energy`](crate::systems::eos::EquationOfState::reference_energy) (`c_v T0` for a
    /// liquid; recorded in the run metadata as `internal_energy_reference`, J/kg).
    pub internal: f64,
    /// Potential energy `sum m U(r)` (J).
    pub potential: f64,
    /// `kinetic + internal + potential` (J), relative to the same reference.
    pub total: f64,
    /// Linear momentum `sum m u` (kg m/s).
    pub momentum: DVec3,
    /// Angular momentum about the origin `sum m r x u` (kg m^2/s).
    pub angular_momentum: DVec3,
    /// Dissipation rate `Phi_D = -sum u_i . Q_i^V` (W), A.2.
    pub dissipation: f64,
    /// Largest speed (m/s).
    pub max_speed: f64,
    /// Smallest density.
    pub min_density: f64,
    /// Largest density.
    pub max_density: f64,
    /// Number of fluid particles.
    pub particles: u64,
    /// The work the walls have done on the fluid since the start, `W_walls` (J; see
    /// [`WallWork`](crate::systems::walls::work::WallWork)): `total - wall_work` is the
    /// invariant of a scene with walls.
    pub wall_work: f64,
    /// `sum_i |m_i e_i|` (J): the scale of the internal energy's round-off, against which
    /// the energy check judges a change of the total.
    pub energy_magnitude: f64,
    /// The plugins' work terms so far, over every rank (J), in the order of
    /// [`ExternalWork::names`](super::ExternalWork::names): `total - wall_work - sum(work)`
    /// is the invariant of a scene whose plugins account for their work.
    pub work: Vec<f64>,
    /// The plugins' work terms' powers at this step's force evaluation, over every rank (W),
    /// in the same order ([`ExternalWork::add_power`](super::ExternalWork::add_power); 0 for
    /// a term accounted otherwise): what a restart's trapezoidal sum continues from.
    pub work_power: Vec<f64>,
    /// The plugins' diagnostics columns, each reduced over the ranks, in the order of
    /// [`DiagnosticsColumns::columns`](super::DiagnosticsColumns::columns) (the walls'
    /// `inside_walls`, `wall_corrections`, `wall_depth_max` in a scene with walls).
    pub columns: Vec<f64>,
}

/// The recent steps' [`Diagnostics`], in order, bounded: it keeps the first row (the
/// reference of the energy check) and at least the last [`capacity`](Self::capacity) rows,
/// at most twice that, so that its memory stays flat over a run of any length. A run with
/// output writes every row to the `diagnostics/` table before it is dropped.
#[derive(Resource, Clone, Debug)]
pub struct DiagnosticsLog {
    first: Option<Diagnostics>,
    rows: Vec<Diagnostics>,
    capacity: usize,
    dropped: u64,
}

impl Default for DiagnosticsLog {
    fn default() -> Self {
        Self::with_capacity(Self::DEFAULT_CAPACITY)
    }
}

impl DiagnosticsLog {
    /// Rows kept by default: 16 384 (at most twice that are held, about 5.5 MB).
    pub const DEFAULT_CAPACITY: usize = 1 << 14;

    /// A log that keeps at least the last `capacity` rows (at least 1).
    pub fn with_capacity(capacity: usize) -> Self {
        Self {
            first: None,
            rows: Vec::new(),
            capacity: capacity.max(1),
            dropped: 0,
        }
    }

    /// Appends a row, dropping the oldest `capacity` rows when `2 capacity` are held.
    pub fn push(&mut self, d: Diagnostics) {
        if self.first.is_none() {
            self.first = Some(d.clone());
        }
        if self.rows.len() >= 2 * self.capacity {
            self.rows.drain(..self.capacity);
            self.dropped += self.capacity as u64;
        }
        self.rows.push(d);
    }

    /// The rows held, oldest first.
    pub fn rows(&self) -> &[Diagnostics] {
        &self.rows
    }

    /// The run's first row (kept even after it is dropped from [`rows`](Self::rows)).
    pub fn first(&self) -> Option<&Diagnostics> {
        self.first.as_ref()
    }

    /// The latest row.
    pub fn last(&self) -> Option<&Diagnostics> {
        self.rows.last()
    }

    /// How many rows have been dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// The number of rows kept at least.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Whether the next [`push`](Self::push) drops rows: a writer flushes before it.
    pub fn full(&self) -> bool {
        self.rows.len() >= 2 * self.capacity
    }
}
