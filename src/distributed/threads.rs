//! Ranks as threads of one process: the same decomposition and exchanges as over MPI, in a
//! test without a launcher.

use super::Communicator;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};

/// One rank of a group of threads that exchange through shared mailboxes.
///
/// ```
/// use ecsph::distributed::{Ranks, ThreadRanks};
///
/// let sums = ThreadRanks::run(2, |comm| {
///     let ranks = Ranks::new(comm);
///     let mut v = [ranks.rank() as f64 + 1.0];
///     ranks.sum(&mut v).unwrap();
///     v[0]
/// });
/// assert_eq!(sums, [3.0, 3.0]);
/// ```
pub struct ThreadRanks {
    rank: usize,
    shared: Arc<Shared>,
}

struct Shared {
    size: usize,
    state: Mutex<State>,
    turn: Condvar,
}

struct State {
    /// `mail[src * size + dst]`.
    mail: Vec<Vec<u8>>,
    arrived: usize,
    generation: u64,
    /// A rank's thread panicked: the others stop waiting for it.
    broken: bool,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Waits until every rank has arrived; panics if a rank's thread panicked.
    fn barrier<'a>(&'a self, mut s: MutexGuard<'a, State>) -> MutexGuard<'a, State> {
        let generation = s.generation;
        s.arrived += 1;
        if s.arrived == self.size {
            s.arrived = 0;
            s.generation += 1;
            self.turn.notify_all();
        } else {
            while s.generation == generation && !s.broken {
                s = self.turn.wait(s).unwrap_or_else(|e| e.into_inner());
            }
        }
        if s.broken {
            drop(s);
            panic!("another rank's thread panicked");
        }
        s
    }
}

/// Marks the group broken when its rank's thread unwinds.
struct PanicGuard(Arc<Shared>);

impl Drop for PanicGuard {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.0.lock().broken = true;
            self.0.turn.notify_all();
        }
    }
}

impl ThreadRanks {
    /// Runs `f` on `size` ranks, one thread each (16 MiB stacks), and returns their results
    /// by rank. A panic on one rank ends the others' waits and is raised here.
    pub fn run<T: Send>(size: usize, f: impl Fn(ThreadRanks) -> T + Sync) -> Vec<T> {
        assert!(size > 0, "ThreadRanks::run needs at least one rank");
        let shared = Arc::new(Shared {
            size,
            state: Mutex::new(State {
                mail: vec![Vec::new(); size * size],
                arrived: 0,
                generation: 0,
                broken: false,
            }),
            turn: Condvar::new(),
        });
        let f = &f;
        std::thread::scope(|scope| {
            let handles: Vec<_> = (0..size)
                .map(|rank| {
                    let shared = shared.clone();
                    std::thread::Builder::new()
                        .name(format!("rank-{rank}"))
                        .stack_size(16 << 20)
                        .spawn_scoped(scope, move || {
                            let _guard = PanicGuard(shared.clone());
                            f(ThreadRanks { rank, shared })
                        })
                        .expect("spawning a rank's thread")
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
                .collect()
        })
    }
}

impl Communicator for ThreadRanks {
    fn rank(&self) -> usize {
        self.rank
    }

    fn size(&self) -> usize {
        self.shared.size
    }

    fn all_to_all(&self, send: Vec<Vec<u8>>) -> Vec<Vec<u8>> {
        let n = self.shared.size;
        assert_eq!(send.len(), n, "all_to_all needs one message per rank");
        let mut s = self.shared.lock();
        for (dst, msg) in send.into_iter().enumerate() {
            s.mail[self.rank * n + dst] = msg;
        }
        let mut s = self.shared.barrier(s);
        let got = (0..n)
            .map(|src| std::mem::take(&mut s.mail[src * n + self.rank]))
            .collect();
        // Nobody writes the next round before everyone has read this one.
        drop(self.shared.barrier(s));
        got
    }
}
