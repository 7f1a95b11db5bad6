//! A memo of simulated push outcomes, exact: an outcome is reused only for tables on which
//! the simulation would have run bit for bit the same.
//!
//! A push's simulation ([`crate::physics::PushSim`]) reads an object's position only if
//! the object entered its world, or through a test that found it far from everything (the
//! activation tests, the riders' neighbours, the free-travel jumps). The simulation reports
//! which objects entered and a zone ([`Influence`]) holding every point at which a standing
//! object could have turned one of those tests. So the outcome of the same sweep holds for
//! another table if every object that entered stands bit-identically where it stood, and
//! every other object stands where it stood or stood and stands outside the zone: step by
//! step, the second simulation then takes every branch the first took, on the same
//! numbers. Objects that never entered keep their place, so the reused outcome puts them
//! where the new table has them.

use crate::physics::Influence;
use crate::push::PushPlan;
use std::collections::HashMap;

/// Entries kept before the memo starts over: bounds its memory (a few hundred kB at ten
/// objects) over long runs of episodes whose old tables never come back.
const CAPACITY: usize = 4096;

/// Slack (m) around the influence zone: a point within it counts as inside, so rounding in
/// the frame change can never put a point the simulation found near outside the zone.
const ZONE_SLACK: f64 = 1e-6;

/// One simulated push: the table before and after, and what the result depends on.
#[derive(Debug, Clone)]
struct Entry {
    before: Vec<[f64; 2]>,
    after: Vec<[f64; 2]>,
    influence: Influence,
}

/// The sweep's bits: the same key exactly when the simulation is driven the same.
type Key = [u64; 6];

fn key(sweep: &PushPlan) -> Key {
    let [a, b] = sweep.start;
    let [c, d] = sweep.end;
    let [e, f] = sweep.dir;
    [a, b, c, d, e, f].map(f64::to_bits)
}

fn same(p: [f64; 2], q: [f64; 2]) -> bool {
    p[0].to_bits() == q[0].to_bits() && p[1].to_bits() == q[1].to_bits()
}

/// Push outcomes of one model's 2D engine, by sweep and table (see the module docs).
#[derive(Debug, Default)]
pub struct PushMemo {
    entries: HashMap<Key, Vec<Entry>>,
    len: usize,
    hits: u64,
    misses: u64,
}

impl PushMemo {
    /// An empty memo.
    pub fn new() -> PushMemo {
        PushMemo::default()
    }

    /// The table after the push `sweep` of the objects at `positions`, if a simulation
    /// already run gives it exactly.
    pub fn get(&mut self, positions: &[[f64; 2]], sweep: &PushPlan) -> Option<Vec<[f64; 2]>> {
        let found = self
            .entries
            .get(&key(sweep))
            .and_then(|entries| entries.iter().find(|e| e.holds_for(positions, sweep)));
        let Some(e) = found else {
            self.misses += 1;
            return None;
        };
        self.hits += 1;
        Some(
            positions
                .iter()
                .enumerate()
                .map(|(j, &p)| {
                    if e.influence.entered(j) {
                        e.after[j]
                    } else {
                        p
                    }
                })
                .collect(),
        )
    }

    /// Records the simulated push `sweep` of `before`, which ended at `after` and read the
    /// table as `influence` says.
    pub fn insert(
        &mut self,
        sweep: &PushPlan,
        before: &[[f64; 2]],
        after: &[[f64; 2]],
        influence: Influence,
    ) {
        if self.len >= CAPACITY {
            self.entries.clear();
            self.len = 0;
        }
        self.entries.entry(key(sweep)).or_default().push(Entry {
            before: before.to_vec(),
            after: after.to_vec(),
            influence,
        });
        self.len += 1;
    }

    /// Lookups answered from the memo, and lookups that needed a simulation.
    pub fn stats(&self) -> (u64, u64) {
        (self.hits, self.misses)
    }
}

impl Entry {
    fn holds_for(&self, positions: &[[f64; 2]], sweep: &PushPlan) -> bool {
        let outside = |p: [f64; 2]| !self.influence.zone_holds(p, sweep, ZONE_SLACK);
        positions.len() == self.before.len()
            && positions
                .iter()
                .zip(&self.before)
                .enumerate()
                .all(|(j, (&p, &q))| {
                    same(p, q) || (!self.influence.entered(j) && outside(p) && outside(q))
                })
    }
}
