//! The simulation box: its bounds and which axes are periodic.

use crate::dim::{Dim, Vector};
use crate::error::SphError;
use bevy_ecs::prelude::*;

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
