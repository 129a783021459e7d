//! The work walls do on the fluid, so that a scene with walls has an energy balance:
//! `E(t) - E(0) = W_walls(t)`, with `E` the fluid's kinetic, internal and potential energy
//! (II.7) and nothing else on the right but the integration error.
//!
//! The fluid-fluid pairs of the pressure force (II.19) and of the summation density (II.13)
//! exchange kinetic and internal energy without loss (II.7-II.11). A wall pair does not: the
//! wall's extrapolated pressure `p_w` (Adami, Hu & Adams 2012, eq. 27) belongs to no energy,
//! and a moving wall compresses the fluid next to it. With `grad_i W_iw = -r_iw F(r_iw)` and
//! the isentropic `m_i de_i/dt = p_i V_i^2 sum_j grad_i W_ij . u_ij`, the pair's share of
//! `dE/dt` is
//!
//! `P_p = sum_(i, w) F(r_iw) [p_w V_w^2 r_iw . u_i + p_i V_i^2 r_iw . u_w]` (W),
//!
//! the first term the work of the wall pressure on the moving fluid (also at a fixed wall),
//! the second the compression by the wall's motion (`u_w` its [`Velocity`]: a
//! [`SurfaceVelocity`](crate::components::SurfaceVelocity) moves no wall particle). The same
//! holds for the continuity form, whose rate is the time derivative of II.13. The dissipation
//! of a wall pair heats the fluid in the wall's frame (see [`dissipation`](crate::systems::dissipation)),
//! so its share is the friction power `P_f = sum_(i, w) Q_iw . u_w^s` with `u_w^s` the
//! surface's velocity, zero at a fixed wall; with [`EntropyForm::Paper`](crate::systems::entropy::EntropyForm)
//! the heating is `-u_i . Q_i^V` and the wall pairs' share is zero.
//!
//! `W_walls` is the trapezoidal integral of `P_p + P_f` over the steps, second order like the
//! kick-drift-kick integrator, so `E - E(0) - W_walls` is the integration error: measured in
//! `VALIDATION.md`. Not included: the density diffusion and particle shifting (not wall terms)
//! and the corrections of [`WallPenetration::PushOut`](super::penetration::WallPenetration).

use crate::clock::Clock;
use crate::components::{DenseIndex, Fluid, Pressure, Velocity, Volume, Wall};
use crate::dim::{Dim, Vector};
use crate::kernel::{Kernel, KernelEval, SmoothingKernel};
use crate::neighbours::NeighbourList;
use crate::systems::gather;
use crate::with_kernel;
use bevy_ecs::prelude::*;

/// The work the walls have done on the fluid (a resource of the wall plugin; 2D: per metre
/// of depth).
#[derive(Resource, Copy, Clone, Debug, Default, PartialEq)]
pub struct WallWork {
    /// `W_walls`, since the start of the run (J).
    pub work: f64,
    /// `P_p` at the latest force evaluation (W).
    pub pressure_power: f64,
    /// `P_f` at the latest force evaluation (W).
    pub friction_power: f64,
    /// `P_p + P_f` at the evaluation before, for the trapezoidal rule (W).
    pub previous_power: f64,
    /// Whether an evaluation has been made (the first has no previous one).
    pub evaluated: bool,
}

impl WallWork {
    /// `P_p + P_f` (W).
    pub fn power(&self) -> f64 {
        self.pressure_power + self.friction_power
    }

    /// The state a run continues from: the work so far and the power of the last evaluation.
    pub fn restored(work: f64, power: f64) -> Self {
        Self {
            work,
            pressure_power: power,
            evaluated: true,
            ..Default::default()
        }
    }
}

/// Scratch of [`wall_pressure_power`].
#[derive(Default)]
pub struct WallWorkScratch<D: Dim> {
    state: Vec<(f64, D::Vector)>,
    out: Vec<f64>,
}

/// `P_p` of every wall particle of `list` (zero at fluid slots), with `state[j] = (p_j V_j^2,
/// u_j)` (N m, m/s).
pub fn wall_pressure_powers<D: Dim, K: Kernel>(
    list: &NeighbourList<D>,
    h: f64,
    state: &[(f64, D::Vector)],
    out: &mut Vec<f64>,
) {
    let kern = KernelEval::<D, K>::new(h);
    list.par_compute(out, |w| {
        if !list.is_wall(w) {
            return 0.0;
        }
        let (pw, uw) = state[w];
        let mut power = 0.0;
        list.for_each_neighbour(w, |f, rwf| {
            // Each pair once over the ranks: on the rank owning the wall (a wall ghost has no
            // list), whose owned wall sees every fluid neighbour, ghosts included.
            if list.is_wall(f) {
                return;
            }
            let (pf, uf) = state[f];
            // r_fw = -r_wf.
            power -= kern.f(rwf.length()) * (pw * rwf.dot(uf) + pf * rwf.dot(uw));
        });
        power
    });
}

/// Writes [`WallWork::pressure_power`] (and clears the friction power the dissipation adds),
/// keeping the previous evaluation's power. In the Walls set, after the wall pressure.
pub fn wall_pressure_power<D: Dim>(
    list: Res<NeighbourList<D>>,
    kernel: Res<SmoothingKernel>,
    mut work: ResMut<WallWork>,
    fluid: Query<(&DenseIndex, &Pressure, &Volume, &Velocity<D>), (With<Fluid>, Without<Wall>)>,
    walls: Query<(&DenseIndex, &Pressure, &Volume, &Velocity<D>), (With<Wall>, Without<Fluid>)>,
    mut scratch: Local<WallWorkScratch<D>>,
) {
    work.previous_power = if work.evaluated { work.power() } else { 0.0 };
    work.evaluated = true;
    work.friction_power = 0.0;
    if list.walls == 0 {
        work.pressure_power = 0.0;
        return;
    }
    let WallWorkScratch { state, out } = &mut *scratch;
    gather(
        state,
        list.len(),
        fluid
            .iter()
            .chain(walls.iter())
            .map(|(d, p, v, u)| (d.0, (p.0 * v.0 * v.0, u.0))),
    );
    with_kernel!(kernel.kind, K => wall_pressure_powers::<D, K>(&list, kernel.h, state, out));
    // In cell order on one thread: the same sum for any thread count.
    work.pressure_power = out.iter().sum();
}

/// A distributed run: the walls' power summed over the ranks (each counts the pairs of the
/// fluid particles it owns), so that every rank's [`WallWork`] is the whole system's. In the
/// BodyForces set, after the pressure and friction powers of the step.
pub fn reduce_wall_power(
    ranks: Option<Res<crate::distributed::Ranks>>,
    mut work: ResMut<WallWork>,
    mut status: ResMut<crate::schedule::RunStatus>,
) {
    let Some(ranks) = crate::distributed::ranks_of(ranks.as_deref()) else {
        return;
    };
    let mut p = [work.pressure_power, work.friction_power];
    match ranks.sum(&mut p) {
        Ok(()) => [work.pressure_power, work.friction_power] = p,
        Err(e) => status.fail(e),
    }
}

/// `W_walls += dt/2 (P_previous + P_now)`. In the Kick set.
pub fn accumulate_wall_work(clock: Res<Clock>, mut work: ResMut<WallWork>) {
    let now = work.power();
    work.work += 0.5 * clock.dt * (work.previous_power + now);
}
