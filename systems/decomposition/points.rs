//! Plain point sets spread over the ranks, for the setup computations that run before the
//! particles exist (the packing of a start, [`relax_share`](crate::scene::relax_share)): each
//! rank holds the points of its part of a bisection of all of them, the other ranks' points
//! within one halo width as ghosts, and values its owners computed refreshed onto them. The
//! same partition, halo criterion and messages as the particles' exchange, on vectors
//! instead of entities, so that no rank ever holds the whole set.

use super::exchange::halo_lists;
use super::{Partition, Partitioning};
use crate::dim::{Dim, Vector};
use crate::distributed::{Ranks, from_bytes, to_bytes};
use crate::domain::Domain;
use crate::error::{SphError, SphResult};

/// A rank's points of a set spread over the ranks: its own (those in its part of space), then
/// its ghosts (query order).
#[derive(Debug, Clone)]
pub(crate) struct SpreadPoints<D: Dim> {
    /// Owned points, then the ghosts (m).
    pub points: Vec<D::Vector>,
    /// Their ids.
    pub ids: Vec<u64>,
    /// Whether each entry is a ghost (empty: none is).
    pub ghost: Vec<bool>,
    /// Number of owned points (the first entries).
    pub owned: usize,
    /// The owned indices each rank holds as ghosts, in the order sent.
    send: Vec<Vec<u32>>,
    /// The ghosts from each rank, in the order received.
    recv: Vec<usize>,
    ranks: Option<Ranks>,
    /// Which rank owns which part of space.
    partition: Partition,
}

/// `id` then the coordinates, as `f64`s.
fn encode<D: Dim>(out: &mut Vec<f64>, id: u64, x: D::Vector) {
    out.push(f64::from_bits(id));
    out.extend((0..D::N).map(|k| x.get(k)));
}

fn coords<D: Dim>(x: D::Vector) -> [f64; 3] {
    std::array::from_fn(|k| if k < D::N { x.get(k) } else { 0.0 })
}

/// The `(id, point)` rows of every message, in source order.
fn decode<D: Dim>(got: &[Vec<u8>], ids: &mut Vec<u64>, points: &mut Vec<D::Vector>) -> Vec<usize> {
    got.iter()
        .map(|bytes| {
            let values: Vec<f64> = from_bytes(bytes).collect();
            for row in values.chunks_exact(D::N + 1) {
                ids.push(row[0].to_bits());
                points.push(D::Vector::from_slice(&row[1..]));
            }
            values.len() / (D::N + 1)
        })
        .collect()
}

impl<D: Dim> SpreadPoints<D> {
    /// All of `points` on one process (no ghosts, nothing exchanged).
    pub fn local(points: Vec<D::Vector>, ids: Vec<u64>) -> Self {
        Self {
            owned: points.len(),
            points,
            ids,
            ghost: Vec::new(),
            send: Vec::new(),
            recv: Vec::new(),
            ranks: None,
            partition: Partition::default(),
        }
    }

    /// Sends each of this rank's `points` (`ids` alongside) to the rank whose part of the
    /// bisection of every rank's points holds it ([`Partition::distributed`]). Collective.
    pub fn scatter(ranks: &Ranks, points: &[D::Vector], ids: &[u64]) -> SphResult<Self> {
        let x: Vec<[f64; 3]> = points.iter().map(|&p| coords::<D>(p)).collect();
        let partition = Partition::distributed(ranks, &x, D::N, Partitioning::Bisection)?;
        let mut out = vec![Vec::new(); ranks.size()];
        for ((x, &p), &id) in x.iter().zip(points).zip(ids) {
            encode::<D>(&mut out[partition.owner(*x)], id, p);
        }
        drop(x);
        let got = ranks.all_to_all(out.iter().map(|v| to_bytes(v)).collect())?;
        drop(out);
        let (mut ids, mut points) = (Vec::new(), Vec::new());
        decode::<D>(&got, &mut ids, &mut points);
        Ok(Self {
            ranks: Some(ranks.clone()),
            partition,
            ..Self::local(points, ids)
        })
    }

    /// Sends every owned point that has left this rank's part to the rank whose part holds
    /// it (a point that moved across a periodic face would otherwise stretch the box around
    /// this rank's points, and the halo with it, across the domain). Collective.
    fn migrate(&mut self) -> SphResult<()> {
        let Some(ranks) = &self.ranks else {
            return Ok(());
        };
        let me = ranks.rank();
        self.points.truncate(self.owned);
        self.ids.truncate(self.owned);
        let mut out = vec![Vec::new(); ranks.size()];
        let mut k = 0;
        while k < self.points.len() {
            let q = self.partition.owner(coords::<D>(self.points[k]));
            if q == me {
                k += 1;
            } else {
                encode::<D>(&mut out[q], self.ids[k], self.points[k]);
                self.points.swap_remove(k);
                self.ids.swap_remove(k);
            }
        }
        let got = ranks.all_to_all(out.iter().map(|v| to_bytes(v)).collect())?;
        decode::<D>(&got, &mut self.ids, &mut self.points);
        self.owned = self.points.len();
        Ok(())
    }

    /// The owned points (m).
    pub fn own(&self) -> &[D::Vector] {
        &self.points[..self.owned]
    }

    /// The owned points, to move (m).
    pub fn own_mut(&mut self) -> &mut [D::Vector] {
        &mut self.points[..self.owned]
    }

    /// Moves the owned points that left this rank's part to their owners, then replaces the
    /// ghosts by the other ranks' points within `width` (m) of the box around this rank's
    /// owned points, at their current positions. Collective.
    pub fn halo(&mut self, domain: &Domain<D>, width: f64) -> SphResult<()> {
        self.migrate()?;
        let Some(ranks) = &self.ranks else {
            return Ok(());
        };
        self.send =
            halo_lists::<D, D::Vector>(ranks, domain, width, &self.points, |&p| coords::<D>(p))?;
        let mut out = Vec::new();
        let messages = self
            .send
            .iter()
            .map(|list| {
                out.clear();
                for &i in list {
                    encode::<D>(&mut out, self.ids[i as usize], self.points[i as usize]);
                }
                to_bytes(&out)
            })
            .collect();
        let got = ranks.all_to_all(messages)?;
        self.recv = decode::<D>(&got, &mut self.ids, &mut self.points);
        self.ghost.clear();
        self.ghost.resize(self.owned, false);
        self.ghost.resize(self.points.len(), true);
        Ok(())
    }

    /// Overwrites the ghosts' entries of `values` (one per point, query order) with their
    /// owners' entries, bit for bit. Collective.
    pub fn refresh(&self, values: &mut [f64]) -> SphResult<()> {
        let Some(ranks) = &self.ranks else {
            return Ok(());
        };
        let messages = self
            .send
            .iter()
            .map(|list| {
                let v: Vec<f64> = list.iter().map(|&i| values[i as usize]).collect();
                to_bytes(&v)
            })
            .collect();
        let got = ranks.all_to_all(messages)?;
        let mut at = self.owned;
        for (q, bytes) in got.iter().enumerate() {
            let n = bytes.len() / 8;
            if n != self.recv[q] || at + n > values.len() {
                return Err(SphError::System(format!(
                    "a point refresh brought {n} values from rank {q} for {} ghosts",
                    self.recv[q]
                )));
            }
            for (v, x) in values[at..at + n].iter_mut().zip(from_bytes(bytes)) {
                *v = x;
            }
            at += n;
        }
        Ok(())
    }

    /// The owned points returned to the ranks their ids came from: rank `q` gave the ids
    /// `first_q..first_q + len_q` and receives each of them into `out[id - first_q]`
    /// (`first`, `out.len()` this rank's). Collective. Fails on overlapping id ranges or an
    /// id outside every range.
    pub fn gather_into(&self, first: u64, out: &mut [D::Vector]) -> SphResult<()> {
        let Some(ranks) = &self.ranks else {
            for (&id, &p) in self.ids.iter().zip(self.own()) {
                out[(id - first) as usize] = p;
            }
            return Ok(());
        };
        let mine = [f64::from_bits(first), f64::from_bits(out.len() as u64)];
        let mut ranges: Vec<(u64, u64, usize)> = ranks
            .all_gather(&to_bytes(&mine))?
            .iter()
            .enumerate()
            .map(|(q, b)| {
                let v: Vec<f64> = from_bytes(b).collect();
                (v[0].to_bits(), v[1].to_bits(), q)
            })
            .filter(|r| r.1 > 0)
            .collect();
        ranges.sort_unstable();
        let overlap = ranges.windows(2).find(|w| w[0].0 + w[0].1 > w[1].0);
        let mut out_msg = vec![Vec::new(); ranks.size()];
        let mut lost = None;
        if overlap.is_none() {
            for (&id, &p) in self.ids.iter().zip(self.own()) {
                let k = ranges.partition_point(|r| r.0 <= id);
                match k.checked_sub(1).map(|k| ranges[k]) {
                    Some((f, n, q)) if id < f + n => encode::<D>(&mut out_msg[q], id, p),
                    _ => lost = lost.or(Some(id)),
                }
            }
        }
        let got = ranks.all_to_all(out_msg.iter().map(|v| to_bytes(v)).collect())?;
        if let Some(w) = overlap {
            return Err(SphError::InvalidParticle {
                id: w[1].0,
                quantity: "id",
                value: w[1].0 as f64,
                reason: "the id ranges two ranks gave overlap: each rank gives its own ids",
            });
        }
        let (mut ids, mut points) = (Vec::new(), Vec::new());
        decode::<D>(&got, &mut ids, &mut points);
        for (id, p) in ids.into_iter().zip(points) {
            match id.checked_sub(first).map(|k| k as usize) {
                Some(k) if k < out.len() => out[k] = p,
                _ => lost = lost.or(Some(id)),
            }
        }
        match lost {
            Some(id) => Err(SphError::InvalidParticle {
                id,
                quantity: "id",
                value: id as f64,
                reason: "no rank gave this id",
            }),
            None => Ok(()),
        }
    }
}
