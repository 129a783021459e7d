//! Dissipative forces `Q_i^V` and their heating: one generic pair system,
//! [`dissipation::<D, M>`](dissipation), over a [`DissipationModel`], and one file per model:
//!
//! - [`monaghan2005`]: the Monaghan-Cleary-Gingold form, II.43, the default (central forces,
//!   `kappa = mu (1 + 2/n)`);
//! - [`morris1997`]: II.46 with `C = 2 mu` (forces along `u_ij`; `lambda = -mu`);
//! - [`espanol_revenga2003`]: III.55, the general Newtonian form with a free `lambda`.
//!
//! Every model is a pair force `Q_ij = -Q_ji` (N). The system adds the total
//! `Q_i^V = sum_j Q_ij` to [`Force`] (and writes it as [`ViscousForce`] on the particles that
//! keep one: [`RecordViscousForce`], the paper's entropy form), and writes the particle's
//! [`ViscousHeating`], half of `-u_ij . Q_ij` summed over its pairs (W), so that
//! `sum_i ViscousHeating_i = -sum_i u_i . Q_i^V = Phi_D` (A.2) exactly.
//!
//! [`fourth_moment`] wraps any model with pair weights that make its lattice quadrature of
//! the fourth moment exact ([`FourthMomentCorrected`]): the shear viscosity as set on any
//! arrangement and `h/dx`.
//!
//! A new model, in any crate, is a type implementing [`DissipationModel`] (its pair force and
//! the continuum viscosities it stands for), added with
//! [`SimulationBuilder::dissipation`](crate::builder::SimulationBuilder::dissipation): the pair
//! loop is monomorphised for it, so it runs at the built-in models' speed.

/// Runs `$body` with `$w` bound to the pair weights of this step: [`Unweighted`] without
/// the fourth-moment correction, its rows of 5 (2D) or 15 (3D) quartics with it (the const
/// width the pair loops unroll over). `$D` is the dimension.
macro_rules! with_weights {
    ($D:ty, $correction:expr, $w:ident => $body:expr) => {
        match $correction {
            None => {
                let $w = &$crate::systems::dissipation::Unweighted;
                $body
            }
            Some(c) if <$D as $crate::dim::Dim>::N == 2 => {
                let $w = &c.rows::<5>();
                $body
            }
            Some(c) => {
                let $w = &c.rows::<15>();
                $body
            }
        }
    };
}

pub mod espanol_revenga2003;
pub mod fourth_moment;
pub mod fused;
pub mod monaghan2005;
pub mod morris1997;

mod sums;
use sums::{DissipationAcc, DissipationSums};
pub use sums::{
    DissipationScratch, PairWeights, Unweighted, WallPairs, dissipation_sums,
    weighted_dissipation_sums,
};

use crate::components::{
    DenseIndex, Fluid, Force, SurfaceVelocity, Velocity, ViscousForce, ViscousHeating, Volume,
    Wall, WallSlipVelocity,
};
use crate::dim::{Dim, Vector};
use crate::error::{SphError, SphResult};
use crate::kernel::{Kernel, KernelEval, SmoothingKernel};
use crate::neighbours::NeighbourList;
use crate::output::{ParticleColumns, RunMetadata};
use crate::plugin::{Family, Scene, SphPlugin};
use crate::schedule::SphSystems;
use crate::simd::Lanes;
use crate::simulation::Simulation;
use crate::systems::gather;
use crate::systems::walls::work::WallWork;
use crate::systems::walls::{WallBoundary, WallSlip};
use crate::with_kernel;
use bevy_ecs::prelude::*;

pub use espanol_revenga2003::EspanolRevenga2003;
pub use fourth_moment::{FourthMomentCorrected, FourthMomentCorrection};
pub use monaghan2005::MonaghanClearyGingold;
pub use morris1997::Morris1997;

/// A dissipation model: a pair force `Q_ij` (N) and the continuum viscosities it
/// discretises. The model is a resource (its parameters), read by [`dissipation::<D, Self>`](dissipation).
pub trait DissipationModel: Resource + Copy + std::fmt::Debug {
    /// Short name, for metadata (`"mcg"`, `"morris"`, ...).
    fn name(&self) -> &'static str;

    /// The shear and second viscosity `(mu, lambda)` (Pa s) of the model's continuum limit:
    /// the time-step control uses `mu_L = 2 mu + lambda`, the metadata records them.
    fn viscosity(&self) -> Viscosity;

    /// `Q_ij / (F(r_ij) V_i V_j)` (N m^(2-n)), the force on `i` from `j` per unit of that factor,
    /// given `u_ij` (m/s), `r_ij` (m) and `r_ij^2` (m^2). `V::DIM` is the dimension `n`.
    fn pair<V: Vector>(&self, uij: V, rij: V, r2: f64) -> V;

    /// [`pair`](Self::pair) of four pairs in lanes (the pair loop's form, [`crate::simd`]):
    /// `uij[k]` and `rij[k]` hold component `k < n` of the four pairs (the rest is unused),
    /// `r2` their `r_ij^2`. The default calls [`pair`](Self::pair) lane by lane; a model
    /// overrides it with lane operations for the vector unit, equal to `pair` bit for bit
    /// (the built-in models do; a test checks it).
    #[inline(always)]
    fn pair4<V: Vector, L: Lanes>(&self, uij: [L; 3], rij: [L; 3], r2: L) -> [L; 3] {
        let (u, r, r2) = (uij.map(L::to_array), rij.map(L::to_array), r2.to_array());
        let mut out = [[0.0; 4]; 3];
        for lane in 0..4 {
            let (mut uv, mut rv) = (V::ZERO, V::ZERO);
            for k in 0..V::DIM {
                uv.set(k, u[k][lane]);
                rv.set(k, r[k][lane]);
            }
            let q = self.pair(uv, rv, r2[lane]);
            for (k, o) in out.iter_mut().enumerate().take(V::DIM) {
                o[lane] = q.get(k);
            }
        }
        out.map(L::from_array)
    }

    /// Checks the parameters for dimension `n` (default: `mu >= 0` and `lambda` finite).
    fn validate(&self, _n: usize) -> SphResult<()> {
        validate_viscosities(self.viscosity())
    }
}

/// `Ok` if `mu` is finite and `>= 0` and `lambda` finite: the check every model's
/// [`DissipationModel::validate`] starts from.
pub fn validate_viscosities(v: Viscosity) -> SphResult<()> {
    crate::error::require_non_negative("mu", v.mu)?;
    if !v.lambda.is_finite() {
        return Err(SphError::InvalidParameter {
            name: "lambda",
            value: v.lambda,
            reason: "must be finite",
        });
    }
    Ok(())
}

/// The dissipation plugin of model `M`: `M` and its [`Viscosity`] as resources,
/// [`dissipation::<D, M>`](dissipation) in the Dissipation set, the heating column.
#[derive(Copy, Clone, Debug)]
pub struct DissipationPlugin<M>(pub M);

impl<D: Dim, M: DissipationModel> SphPlugin<D> for DissipationPlugin<M> {
    fn name(&self) -> &'static str {
        self.0.name()
    }
    fn family(&self) -> Option<Family> {
        Some(Family::of::<DissipationFamily>())
    }
    fn validate(&self, _scene: &Scene<'_, D>) -> SphResult<()> {
        self.0.validate(D::N)
    }
    fn describe(&self, m: &mut RunMetadata) {
        let v = self.0.viscosity();
        m.set("dissipation", self.0.name());
        m.set("mu", v.mu);
        m.set("lambda", v.lambda);
        m.set("kappa", v.bulk::<D>());
    }
    fn columns(&self, columns: &mut ParticleColumns) {
        columns.add_f64::<ViscousHeating>("heating", "W", |c| c.0);
    }
    fn build(&self, sim: &mut Simulation<D>) -> SphResult<()> {
        sim.world_mut().insert_resource(self.0);
        sim.world_mut().insert_resource(self.0.viscosity());
        sim.add_system(SphSystems::Dissipation, dissipation::<D, M>);
        Ok(())
    }
    fn finish(&self, sim: &mut Simulation<D>) -> SphResult<()> {
        fused::fuse_pressure::<D, M>(sim)
    }
}

/// The dissipation models the paper compares (II.43, II.46, III.55), for scenes and studies
/// that choose one at run time. Adding a model to ecsph does not need this list: it is the
/// paper's, not the registry.
#[derive(Copy, Clone, Debug, Default, PartialEq)]
pub enum PaperDissipation {
    /// Monaghan-Cleary-Gingold (II.43), `lambda = mu`. The default.
    #[default]
    MonaghanClearyGingold,
    /// Morris, Fox & Zhu 1997 (II.46, `C = 2 mu`), `lambda = -mu`.
    Morris,
    /// The general Newtonian form (III.55) with a free second viscosity `lambda` (Pa s).
    Newtonian {
        /// Second (Lamé) viscosity `lambda` (Pa s).
        lambda: f64,
    },
}

impl PaperDissipation {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            PaperDissipation::MonaghanClearyGingold => "mcg",
            PaperDissipation::Morris => "morris",
            PaperDissipation::Newtonian { .. } => "newtonian",
        }
    }

    /// The continuum viscosities of the model with shear viscosity `mu` (Pa s).
    pub fn viscosity(self, mu: f64) -> Viscosity {
        match self {
            PaperDissipation::MonaghanClearyGingold => MonaghanClearyGingold { mu }.viscosity(),
            PaperDissipation::Morris => Morris1997 { mu }.viscosity(),
            PaperDissipation::Newtonian { lambda } => {
                EspanolRevenga2003::new(mu, lambda).viscosity()
            }
        }
    }

    /// The model with shear viscosity `mu` (Pa s) as a plugin.
    pub fn plugin<D: Dim>(self, mu: f64) -> Box<dyn SphPlugin<D>> {
        match self {
            PaperDissipation::MonaghanClearyGingold => {
                Box::new(DissipationPlugin(MonaghanClearyGingold { mu }))
            }
            PaperDissipation::Morris => Box::new(DissipationPlugin(Morris1997 { mu })),
            PaperDissipation::Newtonian { lambda } => {
                Box::new(DissipationPlugin(EspanolRevenga2003::new(mu, lambda)))
            }
        }
    }

    /// The model with shear viscosity `mu` (Pa s) and the fourth-moment correction
    /// ([`FourthMomentCorrected`]) as a plugin.
    pub fn corrected_plugin<D: Dim>(self, mu: f64) -> Box<dyn SphPlugin<D>> {
        match self {
            PaperDissipation::MonaghanClearyGingold => {
                Box::new(FourthMomentCorrected(MonaghanClearyGingold { mu }))
            }
            PaperDissipation::Morris => Box::new(FourthMomentCorrected(Morris1997 { mu })),
            PaperDissipation::Newtonian { lambda } => {
                Box::new(FourthMomentCorrected(EspanolRevenga2003::new(mu, lambda)))
            }
        }
    }

    /// Runs the model's [`dissipation`] system once on `world` (which must hold the
    /// neighbour list and the particles), with shear viscosity `mu`: for system-level tests
    /// and operator studies.
    pub fn run_once<D: Dim>(self, world: &mut World, mu: f64) -> SphResult<()> {
        use bevy_ecs::system::RunSystemOnce;
        fn run<D: Dim, M: DissipationModel>(world: &mut World, m: M) -> SphResult<()> {
            world.insert_resource(m);
            world.insert_resource(m.viscosity());
            world
                .run_system_once(dissipation::<D, M>)
                .map_err(|e| SphError::System(e.to_string()))
        }
        match self {
            PaperDissipation::MonaghanClearyGingold => {
                run::<D, _>(world, MonaghanClearyGingold { mu })
            }
            PaperDissipation::Morris => run::<D, _>(world, Morris1997 { mu }),
            PaperDissipation::Newtonian { lambda } => {
                run::<D, _>(world, EspanolRevenga2003::new(mu, lambda))
            }
        }
    }

    /// [`run_once`](Self::run_once) with the fourth-moment correction
    /// ([`FourthMomentCorrected`]): its system first, then the weighted pairs. The
    /// [`FourthMomentCorrection`] stays in `world` (remove it to go back to the plain model).
    pub fn run_corrected_once<D: Dim>(self, world: &mut World, mu: f64) -> SphResult<()> {
        use bevy_ecs::system::RunSystemOnce;
        world.init_resource::<FourthMomentCorrection<D>>();
        world
            .run_system_once(fourth_moment::fourth_moment_correction::<D>)
            .map_err(|e| SphError::System(e.to_string()))?;
        self.run_once::<D>(world, mu)
    }
}

/// The dissipation of model `M` (II.43 for MCG): gathers `u, V` (and the walls'), sums the
/// pairs, adds `Q_i^V` to [`Force`] and writes [`ViscousHeating`] (and [`ViscousForce`] where
/// kept).
pub fn dissipation<D: Dim, M: DissipationModel>(
    list: Res<NeighbourList<D>>,
    kernel: Res<SmoothingKernel>,
    model: Res<M>,
    mut particles: DissipationQuery<D>,
    mut viscous: ViscousForceQuery<D>,
    walls: WallQuery<D>,
    boundary: Option<Res<WallBoundary>>,
    work: Option<ResMut<WallWork>>,
    correction: Option<Res<FourthMomentCorrection<D>>>,
    mut scratch: Local<DissipationScratch<D>>,
) {
    let model = *model;
    let DissipationScratch { vel, wall_u, out } = &mut *scratch;
    let pairs = wall_pairs(&list, boundary.as_deref());
    let velocities = particles.iter().map(|(d, u, v, ..)| (d.0, (u.0, v.0)));
    gather_velocities(&list, pairs, velocities, &walls, vel, wall_u);
    // The correction, when its plugin put it there, is this step's (its system runs first).
    let correction = correction.filter(|c| c.len() == list.len());
    with_weights!(D, correction.as_deref(), w => with_kernel!(kernel.kind, K =>
        weighted_dissipation_sums::<D, K, M, _>(&list, kernel.h, model, w, vel, pairs, wall_u, out)));
    let c = correction.as_deref();
    record_friction(work, pairs, &list, &kernel, model, c, vel, wall_u);
    let out = &*out;
    let one = |d: &DenseIndex, f: &mut Force<D>, heat: &mut ViscousHeating| {
        let (qi, hi) = out[d.0 as usize];
        f.0 += qi;
        heat.0 = hi;
    };
    crate::for_each_particle!(particles, |d, _, _, mut f, mut heat| one(d, f, heat));
    write_viscous_force(&mut viscous, out, |o| o.0);
}

/// The fluid particles that keep `Q_i^V` as a [`ViscousForce`] (those that have the
/// component: see [`RecordViscousForce`]); a dissipation system writes it for them with
/// [`write_viscous_force`].
pub type ViscousForceQuery<'w, 's, D> =
    Query<'w, 's, (&'static DenseIndex, &'static mut ViscousForce<D>), With<Fluid>>;

/// Writes `Q_i^V = q(&out[d])` (N) to every particle of `particles`, `d` its dense index:
/// the last step of a dissipation system, a no-op in a scene that keeps no [`ViscousForce`].
pub fn write_viscous_force<D: Dim, T: Sync>(
    particles: &mut ViscousForceQuery<D>,
    out: &[T],
    q: impl Fn(&T) -> D::Vector + Sync,
) {
    crate::for_each_particle!(particles, |d, mut v| v.0 = q(&out[d.0 as usize]));
}

/// Keeps the dissipative force `Q_i^V` of every fluid particle as a [`ViscousForce`]
/// component (N), for analysis or a user's system that reads it; the paper's entropy form
/// ([`EntropyForm::Paper`](crate::systems::entropy::EntropyForm)) adds it itself. Without it the
/// default model stores no `Q_i^V` (the pairwise heating needs none). Must be added before
/// particles are spawned (the builder's plugins always are).
#[derive(Clone, Copy, Debug, Default)]
pub struct RecordViscousForce;

impl<D: Dim> SphPlugin<D> for RecordViscousForce {
    fn name(&self) -> &'static str {
        "record_viscous_force"
    }
    fn build(&self, sim: &mut Simulation<D>) -> SphResult<()> {
        keep_viscous_force::<D>(sim.world_mut())
    }
}

/// Makes [`ViscousForce`] a required component of [`Fluid`] in `world`, so that every fluid
/// particle spawned from now on has it (bevy's required components). Idempotent. Fails once
/// fluid particles exist (bevy adds a requirement only before its component is used).
pub fn keep_viscous_force<D: Dim>(world: &mut World) -> SphResult<()> {
    use bevy_ecs::component::RequiredComponentsError;
    match world.try_register_required_components::<Fluid, ViscousForce<D>>() {
        Ok(()) | Err(RequiredComponentsError::DuplicateRegistration(..)) => Ok(()),
        Err(_) => Err(SphError::InvalidParameter {
            name: "ViscousForce",
            value: f64::NAN,
            reason: "the viscous force is kept only on particles spawned after the plugin that asks for it (EntropyForm::Paper, RecordViscousForce): add the plugin before spawning fluid particles",
        }),
    }
}

/// How this step's pair sums treat walls: none in the list, free slip, or no slip.
fn wall_pairs<D: Dim>(list: &NeighbourList<D>, boundary: Option<&WallBoundary>) -> WallPairs {
    match (list.walls, boundary.map(|b| b.slip)) {
        (0, _) => WallPairs::None,
        (_, Some(WallSlip::FreeSlip)) => WallPairs::FreeSlip,
        _ => WallPairs::NoSlip,
    }
}

/// Gathers `vel[d] = (u, V)` in cell order from `fluid` (dense index, `(u, V)`) and the
/// walls (their no-slip velocity), and for no-slip walls `wall_u[d]`, the velocity of the
/// wall's surface: the frame of the friction heating.
fn gather_velocities<D: Dim>(
    list: &NeighbourList<D>,
    pairs: WallPairs,
    fluid: impl Iterator<Item = (u32, (D::Vector, f64))>,
    walls: &WallQuery<D>,
    vel: &mut Vec<(D::Vector, f64)>,
    wall_u: &mut Vec<D::Vector>,
) {
    gather(
        vel,
        list.len(),
        fluid.chain(walls.iter().map(|(d, _, slip, v, _)| (d.0, (slip.0, v.0)))),
    );
    if pairs == WallPairs::NoSlip {
        gather(
            wall_u,
            list.len(),
            walls
                .iter()
                .map(|(d, u, _, _, s)| (d.0, u.0 + s.map_or(D::Vector::ZERO, |s| s.0))),
        );
    }
}

/// Writes the walls' friction power into [`WallWork`] (no-slip scenes that record it).
#[allow(clippy::too_many_arguments)]
fn record_friction<D: Dim, M: DissipationModel>(
    work: Option<ResMut<WallWork>>,
    pairs: WallPairs,
    list: &NeighbourList<D>,
    kernel: &SmoothingKernel,
    model: M,
    correction: Option<&FourthMomentCorrection<D>>,
    vel: &[(D::Vector, f64)],
    wall_u: &[D::Vector],
) {
    let (Some(mut work), WallPairs::NoSlip) = (work, pairs) else {
        return;
    };
    work.friction_power = with_weights!(D, correction, w => with_kernel!(kernel.kind, K =>
        friction_power::<D, K, M, _>(list, kernel.h, model, w, vel, wall_u)));
}

/// The friction power of the walls on the fluid, `sum_(i, w) Q_iw . u_w^s` (W), over the wall
/// particles whose surface moves (`wall_u[w] != 0`; zero for fixed walls), in cell order on
/// one thread (see [`WallWork`]). `vel` and `wall_u` as in [`dissipation_sums`], each pair
/// weighted by `weights` as there.
pub fn friction_power<D: Dim, K: Kernel, M: DissipationModel, W: PairWeights<D>>(
    list: &NeighbourList<D>,
    h: f64,
    model: M,
    weights: &W,
    vel: &[(D::Vector, f64)],
    wall_u: &[D::Vector],
) -> f64 {
    let kern = KernelEval::<D, K>::new(h);
    let mut power = 0.0;
    for (w, &uw) in wall_u.iter().enumerate() {
        if uw == D::Vector::ZERO || !list.is_wall(w) {
            continue;
        }
        let (slip, vw) = vel[w];
        list.for_each_neighbour(w, |f, rwf| {
            // Each pair once over the ranks: on the rank owning the wall (a wall ghost has no
            // list), whose owned wall sees every fluid neighbour, ghosts included.
            if list.is_wall(f) {
                return;
            }
            let (uf, vf) = vel[f];
            let r2 = rwf.length_squared();
            // Q_fw, with r_fw = -r_wf and the wall showing its no-slip velocity.
            let fw = kern.f(r2.sqrt()) * weights.weight(f, w, true, -rwf, r2);
            let q = model.pair(uf - slip, -rwf, r2) * (fw * vw * vf);
            power += q.dot(uw);
        });
    }
    power
}

/// The wall particles as the dissipation systems read them.
pub type WallQuery<'w, 's, D> = Query<
    'w,
    's,
    (
        &'static DenseIndex,
        &'static Velocity<D>,
        &'static WallSlipVelocity<D>,
        &'static Volume,
        Option<&'static SurfaceVelocity<D>>,
    ),
    (With<Wall>, Without<Fluid>),
>;

/// The query every dissipation system takes.
pub type DissipationQuery<'w, 's, D> = Query<
    'w,
    's,
    (
        &'static DenseIndex,
        &'static Velocity<D>,
        &'static Volume,
        &'static mut Force<D>,
        &'static mut ViscousHeating,
    ),
    With<Fluid>,
>;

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

/// The dissipation-model family (a scene holds at most one plugin of it): the marker of
/// [`Family::of`](crate::plugin::Family::of).
pub enum DissipationFamily {}

#[cfg(test)]
mod tests;
