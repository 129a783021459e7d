//! The step with its rollback to the last good state, the stop, the finish and the restart.

use super::RefreshAfter;
use super::*;
use crate::clock::Clock;
use crate::components::*;
use crate::dim::Dim;
use crate::domain::Domain;
use crate::error::{SphError, SphResult};
use crate::output::ParquetOutput;
use crate::schedule::RunStatus;
use crate::schedule::take_system_errors;
use crate::state::{ParticleState, StateQuery};
use crate::systems;
use bevy_ecs::prelude::*;
use bevy_ecs::system::RunSystemOnce;

/// The integrator state at the start of the current step (kept only for runs with output),
/// so that a failed step can still leave its last good state on disk.
pub(super) struct LastGood<D: Dim> {
    clock: Option<Clock>,
    state: Vec<ParticleState<D>>,
    walls: Vec<D::Vector>,
    /// The queries, made once: a `World::query` per step costs an allocation each time and
    /// grows the World's bookkeeping (resident memory rose by ~16 bytes per step).
    queries: Option<(FluidStateQuery<D>, WallPositionQuery<D>)>,
}

pub(super) type FluidStateQuery<D> = QueryState<StateQuery<D>, With<Fluid>>;
pub(super) type WallPositionQuery<D> =
    QueryState<&'static mut Position<D>, (With<Wall>, Without<Fluid>)>;

impl<D: Dim> Default for LastGood<D> {
    fn default() -> Self {
        Self {
            clock: None,
            state: Vec::new(),
            walls: Vec::new(),
            queries: None,
        }
    }
}

impl<D: Dim> LastGood<D> {
    fn queries(&mut self, world: &mut World) -> (FluidStateQuery<D>, WallPositionQuery<D>) {
        self.queries
            .take()
            .unwrap_or_else(|| (world.query_filtered(), world.query_filtered()))
    }

    fn capture(&mut self, world: &mut World) {
        self.clock = Some(world.resource::<Clock>().clone());
        let (mut q, mut w) = self.queries(world);
        self.state.clear();
        self.state
            .extend(q.iter(world).map(|item| ParticleState::read(&item)));
        self.walls.clear();
        self.walls.extend(w.iter(world).map(|r| r.0));
        self.queries = Some((q, w));
    }

    /// Puts the captured state back; false if there is none or the particles changed.
    fn restore(&mut self, world: &mut World) -> bool {
        let Some(clock) = self.clock.take() else {
            return false;
        };
        let (mut q, mut w) = self.queries(world);
        let same =
            q.iter(world).count() == self.state.len() && w.iter(world).count() == self.walls.len();
        if same {
            for (mut item, s) in q.iter_mut(world).zip(&self.state) {
                s.write(&mut item);
            }
            for (mut r, &r0) in w.iter_mut(world).zip(&self.walls) {
                r.0 = r0;
            }
            *world.resource_mut::<Clock>() = clock;
        }
        self.queries = Some((q, w));
        same
    }
}

impl<D: Dim> Simulation<D> {
    pub(crate) fn run_once<M>(&mut self, system: impl IntoSystem<(), (), M>) -> SphResult<()> {
        self.world
            .run_system_once(system)
            .map_err(|e| SphError::System(e.to_string()))?;
        self.take_error()
    }

    pub(crate) fn take_error(&mut self) -> SphResult<()> {
        if let Some(message) = take_system_errors() {
            return Err(SphError::System(message));
        }
        match self.world.resource_mut::<RunStatus>().error.take() {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }

    /// Checks the particles ([`systems::checks::validate_particles`]). In a distributed run
    /// every rank gets the same verdict (a rank's share of a scene built per rank may hold a
    /// bad particle, or none at all: only an empty system is an empty scene).
    pub(super) fn validate_particles(&mut self) -> SphResult<()> {
        let local = systems::checks::validate_particles::<D>(&mut self.world);
        let Some(ranks) = self.ranks().cloned() else {
            return local;
        };
        let empty = matches!(local, Err(SphError::EmptyScene));
        self.agree_across_ranks(if empty { Ok(()) } else { local })?;
        let mut held = [if empty { 0.0 } else { 1.0 }];
        ranks.sum(&mut held)?;
        if held[0] == 0.0 {
            return Err(SphError::EmptyScene);
        }
        Ok(())
    }

    /// Builds the schedule (reporting ambiguities), checks the particles, wraps those placed
    /// outside a periodic box into it, and evaluates the forces of the initial state. Called by the first [`step`](Self::step) if needed.
    pub fn initialize(&mut self) -> SphResult<()> {
        if self.world.resource::<Clock>().ready {
            return Ok(());
        }
        let _span = tracing::debug_span!("initialize").entered();
        self.schedule
            .initialize(&mut self.world)
            .map_err(|e| SphError::Schedule(e.to_string(self.schedule.graph(), &self.world)))?;
        self.validate_particles()?;
        self.wrap_into_periodic_box();
        self.schedule.run(&mut self.world);
        let result = self.take_error();
        self.agree_across_ranks(result)
    }

    /// A distributed run's closing agreement of a step ([`Ranks::end_step`]): this rank's
    /// result, or another rank's failure.
    ///
    /// [`Ranks::end_step`]: crate::distributed::Ranks::end_step
    pub(crate) fn agree_across_ranks(&mut self, result: SphResult<()>) -> SphResult<()> {
        let Some(ranks) = self.ranks().cloned() else {
            return result;
        };
        ranks.end_step(result.as_ref().err())?;
        result
    }

    /// Puts every particle placed outside a periodic box back into it (its periodic image),
    /// as the drift does with every particle that crosses a face: the cell grid and the
    /// minimum-image separations assume positions inside the box.
    pub(super) fn wrap_into_periodic_box(&mut self) {
        let domain = self.world.resource::<Domain<D>>().clone();
        if !domain.periodic[..D::N].iter().any(|&p| p) {
            return;
        }
        let mut wrapped_count = 0usize;
        for mut r in self
            .world
            .query::<&mut Position<D>>()
            .iter_mut(&mut self.world)
        {
            let wrapped = domain.wrap(r.0);
            if wrapped != r.0 {
                r.0 = wrapped;
                wrapped_count += 1;
            }
        }
        if wrapped_count > 0 {
            tracing::warn!(
                particles = wrapped_count,
                "particles placed outside the periodic box were wrapped into it"
            );
        }
    }

    /// Advances one step. With output every `dt` of simulated time, the step is shortened
    /// to land on the next output time.
    pub fn step(&mut self) -> SphResult<()> {
        self.initialize()?;
        let next = self
            .world
            .get_resource::<ParquetOutput>()
            .and_then(|o| o.next_time());
        if let Some(t_out) = next {
            let mut clock = self.world.resource_mut::<Clock>();
            let left = t_out - clock.time;
            if left > 0.0 && clock.dt > left {
                clock.dt = left;
            }
        }
        let keep = self.world.contains_resource::<ParquetOutput>();
        if keep {
            self.last_good.capture(&mut self.world);
        }
        let (step, time, limit_before) = {
            let c = self.world.resource::<Clock>();
            (c.step, c.time, c.limit)
        };
        let span = tracing::debug_span!("step", step, time).entered();
        self.schedule.run(&mut self.world);
        let result = self.take_error();
        let result = self.agree_across_ranks(result);
        match &result {
            Ok(()) => {
                let c = self.world.resource::<Clock>();
                tracing::debug!(dt = c.dt, limit = c.limit.name(), "step done");
                if c.limit != limit_before {
                    tracing::info!(
                        step = c.step,
                        time = c.time,
                        dt = c.dt,
                        "time step now limited by the {} limit (was {})",
                        c.limit.name(),
                        limit_before.name()
                    );
                }
            }
            Err(e) => {
                tracing::error!(error = %e, "step failed");
                drop(span);
                self.record_failure(e);
            }
        }
        result?;
        self.stop_if_requested()
    }

    /// After a completed step: if a [`StopRequest`](crate::stop::StopRequest) is pending,
    /// finishes the output and returns [`SphError::Interrupted`].
    pub(super) fn stop_if_requested(&mut self) -> SphResult<()> {
        let local = self
            .world
            .get_resource::<crate::stop::StopRequest>()
            .and_then(|s| s.pending());
        // A distributed run stops after the same step on every rank, whichever was asked.
        let ranks = self.ranks().cloned();
        let (reason, on_rank) = match ranks {
            Some(ranks) => match ranks.agree_stop(local) {
                Some((rank, reason)) => (reason, Some((rank, ranks.size()))),
                None => return Ok(()),
            },
            None => match local {
                Some(reason) => (reason, None),
                None => return Ok(()),
            },
        };
        self.finish()?;
        let snapshot = self
            .world
            .get_resource::<ParquetOutput>()
            .and_then(|o| o.last_snapshot_path())
            .map(|p| p.display().to_string());
        let c = self.world.resource::<Clock>();
        let error = SphError::Interrupted {
            reason: match on_rank {
                Some((rank, size)) => format!("{} on rank {rank} of {size}", reason.describe()),
                None => reason.describe(),
            },
            exit_status: reason.exit_status(),
            step: c.step,
            time: c.time,
            snapshot,
        };
        tracing::info!(%error, "run stopped");
        Err(error)
    }

    /// After a failed step of a run with output: flushes the diagnostics, writes the failing
    /// state under `failure/`, then puts the state of the start of the step (the last good
    /// one) back into the World and writes it as a regular, restartable snapshot in
    /// `particles/` (unless that step's snapshot exists). Best effort: the step's own error
    /// is what the caller gets; the World is left holding the last good state.
    pub(super) fn record_failure(&mut self, error: &SphError) {
        let Some(mut out) = self.world.remove_resource::<ParquetOutput>() else {
            return;
        };
        let _ = out.flush_diagnostics::<D>(&mut self.world);
        let _ = out.write_failure::<D>(&mut self.world, error);
        // A distributed run's step changed the particles a rank holds, and the refresh below
        // would wait for the other ranks: the failing state is all this rank leaves.
        let distributed = self.ranks().is_some();
        if !distributed && self.last_good.restore(&mut self.world) {
            let refreshed = self.refresh(RefreshAfter::FailedStep).is_ok();
            let step = self.world.resource::<Clock>().step;
            if refreshed && out.last_snapshot() != Some(step) {
                let _ = out.write_snapshot::<D>(&mut self.world);
            }
        }
        self.world.insert_resource(out);
    }

    /// Ends the run's output explicitly: writes a final snapshot (unless one was just
    /// written at this step) and the remaining diagnostics rows. Returns every file written.
    pub fn finish(&mut self) -> SphResult<Vec<std::path::PathBuf>> {
        let Some(mut out) = self.world.remove_resource::<ParquetOutput>() else {
            return Ok(Vec::new());
        };
        let step = self.world.resource::<Clock>().step;
        let mut result = Ok(());
        if out.last_snapshot() != Some(step) && self.world.resource::<Clock>().ready {
            result = out.write_snapshot::<D>(&mut self.world).map(|_| ());
        }
        let result = result.and_then(|_| out.flush_diagnostics::<D>(&mut self.world).map(|_| ()));
        let files = out.files.clone();
        self.world.insert_resource(out);
        result.map(|_| files)
    }

    /// Loads a `particles/` snapshot (written by a run of the same dimension) into this
    /// simulation, which must hold no fluid particles yet ([`despawn_fluid`](Self::despawn_fluid)
    /// clears a scene's initial state), and continues from it: stepping on
    /// reproduces the original run bit for bit. A snapshot of a run split over ranks is
    /// the same step's files of every rank (`step-<step>.r*.parquet`), all of whose footers
    /// are checked; a run on one rank reads them whole, a rank of a distributed run reads
    /// the row groups that meet its part of space and keeps the rows in it
    /// ([`read_own_part`](crate::systems::decomposition::read_own_part)), so that a run
    /// on any number of ranks continues it and none holds the whole scene. A scene with the
    /// continuity form of the density continues bit for bit too, unless particles moved after
    /// the last neighbour search of the step written (shifting, a push-out from a wall): its
    /// first step's drift sums over a list rebuilt at the restored positions.
    pub fn restart_from(&mut self, path: impl AsRef<std::path::Path>) -> SphResult<()> {
        use crate::systems::decomposition::{Decomposition, DomainDecomposition, read_own_part};
        let path = path.as_ref();
        // Each rank of a distributed run reads the rows in its part of space, and every rank
        // agrees on the outcome (a damaged file is read by one rank only).
        let config = self
            .world
            .get_resource::<DomainDecomposition>()
            .filter(|c| c.ranks.size() > 1)
            .cloned();
        let (read, info) = match config {
            Some(config) => match read_own_part(&config, D::N, path) {
                Ok((snapshot, info)) => (Ok(snapshot), Some(info)),
                Err(e) => (Err(e), None),
            },
            None => (
                crate::output::restart::read_snapshot_share(path, self.share()),
                None,
            ),
        };
        let read = read.and_then(|snapshot| snapshot.restore::<D>(&mut self.world, path));
        self.agree_across_ranks(read)?;
        // The decomposition starts afresh, on whatever number of ranks this run has: its
        // first exchange cuts space as the read did, on the restored positions (or the first
        // drift's), so that it moves only what that drift carried across a cut.
        if let Some(mut d) = self.world.get_resource_mut::<Decomposition>() {
            *d = Decomposition::default();
            d.restart = info;
        }
        let c = self.world.resource::<Clock>();
        tracing::info!(path = %path.display(), step = c.step, time = c.time, "restarted from a snapshot");
        self.schedule
            .initialize(&mut self.world)
            .map_err(|e| SphError::Schedule(e.to_string(self.schedule.graph(), &self.world)))?;
        self.validate_particles().map_err(|e| match e {
            SphError::EmptyScene => SphError::Restart {
                path: path.display().to_string(),
                reason: "the snapshot holds no fluid particles (a run continues from a \
                         particles table with at least one fluid row)"
                    .into(),
            },
            e => e,
        })?;
        self.refresh(RefreshAfter::Restart)?;
        Ok(())
    }

    /// Advances `n` steps.
    pub fn run_steps(&mut self, n: u64) -> SphResult<()> {
        for _ in 0..n {
            self.step()?;
        }
        Ok(())
    }

    /// Advances until `t_end` (s), shortening the last step to land on it.
    pub fn run_until(&mut self, t_end: f64) -> SphResult<()> {
        self.initialize()?;
        loop {
            let clock = self.world.resource::<Clock>();
            let left = t_end - clock.time;
            if left <= 1e-12 * t_end.abs().max(clock.dt) {
                return Ok(());
            }
            if clock.dt > left {
                self.world.resource_mut::<Clock>().dt = left;
            }
            self.step()?;
        }
    }
}
