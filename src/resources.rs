//! Resources: the parameters and the global state of a scene.

use crate::dim::{Dim, Vector};
use crate::error::SphError;
use bevy_ecs::prelude::*;
use glam::DVec3;

/// The simulation box. Periodic axes wrap; the others bound the particles when their limits
/// are finite (a particle outside is an error) and are open when infinite.
#[derive(Resource, Clone, Debug, PartialEq)]
pub struct Domain<D: Dim> {
    /// Lower corner (m).
    pub lower: D::Vector,
    /// Upper corner (m).
    pub upper: D::Vector,
    /// Which axes are periodic (entries past `n` are ignored).
    pub periodic: [bool; 3],
}

impl<D: Dim> Domain<D> {
    /// A box periodic along every axis.
    pub fn periodic(lower: D::Vector, upper: D::Vector) -> Self {
        Self {
            lower,
            upper,
            periodic: [true; 3],
        }
    }

    /// A closed, non-periodic box: particles must stay inside.
    pub fn bounded(lower: D::Vector, upper: D::Vector) -> Self {
        Self {
            lower,
            upper,
            periodic: [false; 3],
        }
    }

    /// No box at all (a free blob): the cell grid follows the particles.
    pub fn unbounded() -> Self {
        Self {
            lower: D::Vector::splat(f64::NEG_INFINITY),
            upper: D::Vector::splat(f64::INFINITY),
            periodic: [false; 3],
        }
    }

    /// Box length along axis `k` (m).
    pub fn length(&self, k: usize) -> f64 {
        self.upper.get(k) - self.lower.get(k)
    }

    /// Whether axis `k` is periodic.
    pub fn is_periodic(&self, k: usize) -> bool {
        self.periodic[k]
    }

    /// The minimum-image separation `a - b` (m).
    #[inline(always)]
    pub fn separation(&self, a: D::Vector, b: D::Vector) -> D::Vector {
        let mut d = a - b;
        for k in 0..D::N {
            if self.periodic[k] {
                let l = self.length(k);
                let x = d.get(k);
                if x > 0.5 * l {
                    d.set(k, x - l);
                } else if x < -0.5 * l {
                    d.set(k, x + l);
                }
            }
        }
        d
    }

    /// `r` wrapped into the box along the periodic axes.
    #[inline(always)]
    pub fn wrap(&self, mut r: D::Vector) -> D::Vector {
        for k in 0..D::N {
            if self.periodic[k] {
                let (lo, l) = (self.lower.get(k), self.length(k));
                let x = r.get(k);
                if x < lo || x >= lo + l {
                    let mut y = x - l * ((x - lo) / l).floor();
                    // Round-off can land exactly on the upper face.
                    if y >= lo + l {
                        y -= l;
                    }
                    r.set(k, y);
                }
            }
        }
        r
    }

    /// Whether `r` lies inside the box along the non-periodic axes.
    pub fn contains(&self, r: D::Vector) -> bool {
        (0..D::N).all(|k| {
            self.periodic[k] || (r.get(k) >= self.lower.get(k) && r.get(k) <= self.upper.get(k))
        })
    }

    /// Checks the box itself and that a support radius fits it.
    pub fn validate(&self, radius: f64) -> Result<(), SphError> {
        for k in 0..D::N {
            if self.periodic[k] {
                let l = self.length(k);
                if !(l.is_finite() && l > 0.0) {
                    return Err(SphError::InvalidParameter {
                        name: "domain length",
                        value: l,
                        reason: "a periodic axis needs a finite, positive length",
                    });
                }
                if 2.0 * radius > l {
                    return Err(SphError::SupportTooLarge {
                        radius,
                        length: l,
                        axis: k,
                    });
                }
            } else if self.upper.get(k) < self.lower.get(k) {
                return Err(SphError::InvalidParameter {
                    name: "domain upper",
                    value: self.upper.get(k),
                    reason: "the upper corner must not lie below the lower corner",
                });
            }
        }
        Ok(())
    }
}

/// Simulated time and step count.
#[derive(Resource, Clone, Debug, Default, PartialEq)]
pub struct Clock {
    /// Simulated time `t` (s).
    pub time: f64,
    /// Completed steps.
    pub step: u64,
    /// The step to take next (s), set by the time-step system.
    pub dt: f64,
    /// Which limit set `dt`.
    pub limit: DtLimit,
    /// Whether forces have been evaluated once, so that the integrator may kick.
    pub ready: bool,
    /// The first step's `dt` (s), the reference of the `dt` floor.
    pub first_dt: f64,
}

/// Which constraint set the time step.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq, Hash)]
pub enum DtLimit {
    /// Not yet computed.
    #[default]
    None,
    /// Acoustic CFL: `C_cfl h / (c + |u|max)`.
    Acoustic,
    /// Viscous: `C_nu rho h^2 / mu_L`, `mu_L = 2 mu + lambda`.
    Viscous,
    /// Force: `C_f sqrt(h / |a|max)`.
    Force,
    /// The user's maximum step.
    Maximum,
    /// A fixed step set by the user.
    Fixed,
}

impl DtLimit {
    /// Lower-case name for tables.
    pub fn name(self) -> &'static str {
        match self {
            DtLimit::None => "none",
            DtLimit::Acoustic => "acoustic",
            DtLimit::Viscous => "viscous",
            DtLimit::Force => "force",
            DtLimit::Maximum => "maximum",
            DtLimit::Fixed => "fixed",
        }
    }

    /// Parses [`DtLimit::name`].
    pub fn from_name(name: &str) -> Option<Self> {
        [
            DtLimit::None,
            DtLimit::Acoustic,
            DtLimit::Viscous,
            DtLimit::Force,
            DtLimit::Maximum,
            DtLimit::Fixed,
        ]
        .into_iter()
        .find(|l| l.name() == name)
    }
}

/// Time-step control (the explicit limits of weakly-compressible SPH, Monaghan 1992 and
/// Morris et al. 1997, with the viscous limit on the longitudinal viscosity):
/// `dt = min(C_cfl h / (c0 + |u|max), C_nu rho_min h^2 / mu_L, C_f sqrt(h / |a|max), dt_max)`.
#[derive(Resource, Copy, Clone, Debug, PartialEq)]
pub struct TimeStepping {
    /// Acoustic CFL factor `C_cfl`.
    pub cfl: f64,
    /// Viscous factor `C_nu`.
    pub viscous: f64,
    /// Force factor `C_f`.
    pub force: f64,
    /// Upper bound on `dt` (s).
    pub dt_max: f64,
    /// A fixed step (s), overriding the limits (for convergence studies).
    pub fixed: Option<f64>,
}

impl TimeStepping {
    /// Checks the factors (finite, positive) and `dt_max` (positive).
    pub fn validate(&self) -> Result<(), SphError> {
        let positive = crate::error::require_positive;
        positive("time_stepping.cfl", self.cfl)?;
        positive("time_stepping.viscous", self.viscous)?;
        positive("time_stepping.force", self.force)?;
        if !(self.dt_max > 0.0) {
            return Err(SphError::InvalidParameter {
                name: "time_stepping.dt_max",
                value: self.dt_max,
                reason: "must be positive",
            });
        }
        if let Some(dt) = self.fixed {
            positive("time_stepping.fixed", dt)?;
        }
        Ok(())
    }
}

impl Default for TimeStepping {
    fn default() -> Self {
        Self {
            cfl: 0.25,
            viscous: 0.125,
            force: 0.25,
            dt_max: f64::INFINITY,
            fixed: None,
        }
    }
}

/// The continuum viscosities of a scene's dissipation model (Pa s): shear `mu` and second
/// (Lamé) `lambda`. Inserted by the dissipation plugin from
/// [`PaperDissipation::viscosity`](crate::systems::dissipation::DissipationModel::viscosity).
#[derive(Resource, Copy, Clone, Debug, PartialEq)]
pub struct Viscosity {
    /// Dynamic (shear) viscosity `mu` (Pa s).
    pub mu: f64,
    /// Second viscosity `lambda` (Pa s): `mu` for MCG, `-mu` for Morris.
    pub lambda: f64,
}

impl Viscosity {
    /// Longitudinal viscosity `mu_L = 2 mu + lambda` (Pa s): the rate at which a compression
    /// wave diffuses, and so what the viscous time-step limit must use (`3 mu` for MCG).
    pub fn longitudinal(&self) -> f64 {
        2.0 * self.mu + self.lambda
    }

    /// Bulk viscosity `kappa = lambda + 2 mu / n` (II.41) (Pa s).
    pub fn bulk<D: Dim>(&self) -> f64 {
        self.lambda + 2.0 * self.mu / D::N as f64
    }
}

/// Whether the scene's total energy is an invariant: false when a plugin does work on the
/// fluid from outside (walls, shifting; see
/// [`SphPlugin::conserves_energy`](crate::plugin::SphPlugin::conserves_energy)), and the energy
/// check of [`StabilityChecks`](crate::systems::checks::StabilityChecks) is then not applied.
#[derive(Resource, Copy, Clone, Debug, PartialEq, Eq)]
pub struct EnergyInvariant(pub bool);

impl Default for EnergyInvariant {
    fn default() -> Self {
        Self(true)
    }
}

/// How viscous heating enters the entropy equation (II.12).
#[derive(Resource, Copy, Clone, Debug, Default, PartialEq, Eq)]
pub enum EntropyForm {
    /// `m_i T_i ds_i/dt = sum_j` half of each pair's dissipation `-u_ij . Q_ij`
    /// (`(n+2) mu sum_j F (u_ij.e_ij)^2 V_i V_j` for MCG). The default: it is invariant under a
    /// Galilean boost and never negative for MCG and Morris, so every particle's entropy obeys
    /// the second law in every frame; the total is the same as the paper's form.
    #[default]
    PairwiseSplit,
    /// The paper's II.12, `m_i T_i ds_i/dt = -u_i . Q_i^V`: same total, but frame-dependent per
    /// particle and may be negative.
    Paper,
}

impl EntropyForm {
    /// Lower-case name for metadata.
    pub fn name(self) -> &'static str {
        match self {
            EntropyForm::PairwiseSplit => "pairwise_split",
            EntropyForm::Paper => "paper",
        }
    }
}

/// A uniform body force per unit mass `f` (m/s^2), e.g. gravity; its potential is
/// `U(r) = -f . r` (II.7).
#[derive(Resource, Copy, Clone, Debug, Default, PartialEq)]
pub struct BodyForce<D: Dim>(pub D::Vector);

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
    /// [`reference_energy`](crate::eos::EquationOfState::reference_energy) (`c_v T0` for a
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
    /// Fluid particles found inside a wall this step (`systems::walls::penetration`).
    pub inside_walls: u64,
    /// Of those, how many were put back on the wall surface (`WallPenetration::PushOut`).
    pub wall_corrections: u64,
    /// The deepest of them, measured along the way it came in (m; 0 when none).
    pub wall_depth_max: f64,
    /// The work the walls have done on the fluid since the start, `W_walls` (J; see
    /// [`WallWork`](crate::systems::walls::work::WallWork)): `total - wall_work` is the
    /// invariant of a scene with walls.
    pub wall_work: f64,
    /// `sum_i |m_i e_i|` (J): the scale of the internal energy's round-off, against which
    /// the energy check judges a change of the total.
    pub energy_magnitude: f64,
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

/// How wall particles act on the fluid's dissipation term.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq)]
pub enum WallSlip {
    /// No-slip: the wall shows the fluid the mirrored velocity `2 u_w - u~_w` (Adami, Hu &
    /// Adams 2012), so the fluid's velocity goes to `u_w` at the wall surface.
    #[default]
    NoSlip,
    /// Free-slip: walls take no part in the dissipation term (no shear stress at the wall);
    /// pressure still keeps the fluid out.
    FreeSlip,
}

impl WallSlip {
    /// Name, for metadata.
    pub fn name(self) -> &'static str {
        match self {
            WallSlip::NoSlip => "no-slip",
            WallSlip::FreeSlip => "free-slip",
        }
    }
}

/// The wall treatment of a scene with [`Wall`](crate::components::Wall) particles: the
/// generalised wall boundary condition of Adami, Hu & Adams (2012), see `systems::walls`.
#[derive(Resource, Copy, Clone, Debug, Default, PartialEq)]
pub struct WallBoundary {
    /// Velocity condition for the dissipation term.
    pub slip: WallSlip,
    /// What a fluid particle found inside a wall does to the run (default: an error).
    pub penetration: crate::systems::walls::penetration::WallPenetration,
}

/// How the density (and so the volume `V = m / rho`) of a fluid particle is obtained.
#[derive(Resource, Copy, Clone, Debug, Default, PartialEq)]
pub enum DensityForm {
    /// Summation (II.13, II.16), the paper's form: `rho_i = m_i sum_j W_ij`. Exact energy
    /// budget; at a free surface the missing neighbours lower `rho` (the kernel's truncated
    /// support), so a free surface feels a spurious tension.
    #[default]
    Summation,
    /// The continuity equation in the volume form consistent with II.19,
    /// `drho_i/dt = -m_i sum_j F(r_ij) u_ij . r_ij` (the time derivative of II.13), plus the
    /// density diffusion of Molteni & Colagrossi (2009),
    /// `2 delta h c0 sum_j (rho_j - rho_i) F(r_ij) V_j` (kg/(m^n s)), which damps the
    /// acoustic noise the continuity form lets grow. A free surface keeps `rho = rho0`.
    /// `delta = 0` gives the bare continuity equation, whose energy budget closes like the
    /// summation's up to the time-integration error.
    Continuity {
        /// Diffusion coefficient `delta` (dimensionless; 0.1 is usual).
        delta: f64,
    },
}

impl DensityForm {
    /// Name, for metadata.
    pub fn name(&self) -> String {
        match self {
            DensityForm::Summation => "summation (II.13)".into(),
            DensityForm::Continuity { delta } => {
                format!("continuity (time derivative of II.13), delta-SPH diffusion delta={delta}")
            }
        }
    }
}
