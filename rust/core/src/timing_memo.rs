//! A memo of the arm's timings across the tables of an episode, exact: the timing model is a
//! pure function of its inputs, so a timing is reused only for bit-identical inputs.
//!
//! Most of an action mask's cost is the timing model's IK and collision check, and most of
//! it repeats from one table to the next: a pick's grasp side depends on the object's
//! position alone ([`Timing::grasp`]), a push's timing on the ends of its sweep alone
//! ([`Timing::push`]), and an action moves only some of the objects. Entries live for two
//! generations: a generation ends when it holds `limit` entries, and an entry found in the
//! older one is carried into the newer, so what the last few tables used stays and the rest
//! is dropped.

use crate::robot::timing::{ActionTiming, Grasp, Infeasible, Timing};
use std::collections::HashMap;
use std::hash::Hash;

/// Two generations of entries, the older dropped when the newer fills.
#[derive(Debug)]
struct Generations<K, V> {
    current: HashMap<K, V>,
    previous: HashMap<K, V>,
    limit: usize,
}

impl<K: Hash + Eq, V: Clone> Generations<K, V> {
    fn new(limit: usize) -> Generations<K, V> {
        Generations {
            current: HashMap::new(),
            previous: HashMap::new(),
            limit: limit.max(1),
        }
    }

    /// The entry of `key`, computed by `f` if neither generation holds it.
    fn get_or_compute(&mut self, key: K, f: impl FnOnce() -> V) -> V {
        if let Some(v) = self.current.get(&key) {
            return v.clone();
        }
        let v = self.previous.remove(&key).unwrap_or_else(f);
        if self.current.len() >= self.limit {
            self.previous = std::mem::take(&mut self.current);
        }
        self.current.insert(key, v.clone());
        v
    }

    fn clear(&mut self) {
        self.current.clear();
        self.previous.clear();
    }
}

/// A point's bits: the same key exactly when the timing model is given the same number.
fn bits(p: [f64; 2]) -> [u64; 2] {
    p.map(f64::to_bits)
}

/// Grasps and push timings of one timing model (see the module docs).
#[derive(Debug)]
pub struct TimingMemo {
    grasps: Generations<[u64; 2], Result<Grasp, Infeasible>>,
    pushes: Generations<[u64; 4], Result<ActionTiming, Infeasible>>,
}

impl TimingMemo {
    /// An empty memo whose generations hold `limit` grasps and `limit` push timings each.
    pub fn new(limit: usize) -> TimingMemo {
        TimingMemo {
            grasps: Generations::new(limit),
            pushes: Generations::new(limit),
        }
    }

    /// Forgets every entry.
    pub fn clear(&mut self) {
        self.grasps.clear();
        self.pushes.clear();
    }

    /// [`Timing::grasp`] of the object at `p`.
    pub fn grasp(&mut self, timing: &Timing, p: [f64; 2]) -> Result<Grasp, Infeasible> {
        self.grasps.get_or_compute(bits(p), || timing.grasp(p))
    }

    /// [`Timing::push`] from `s` to `e`.
    pub fn push(
        &mut self,
        timing: &Timing,
        s: [f64; 2],
        e: [f64; 2],
    ) -> Result<ActionTiming, Infeasible> {
        let [a, b] = bits(s);
        let [c, d] = bits(e);
        self.pushes
            .get_or_compute([a, b, c, d], || timing.push(s, e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::robot::Ur5;

    fn timing() -> Timing {
        Timing::new(Ur5::embedded(), Config::default().timing).unwrap()
    }

    #[test]
    fn a_generation_that_fills_drops_the_older_and_keeps_what_was_used() {
        let mut g: Generations<u32, u32> = Generations::new(2);
        let mut computed = Vec::new();
        let mut get = |g: &mut Generations<u32, u32>, k| {
            g.get_or_compute(k, || {
                computed.push(k);
                10 * k
            })
        };
        assert_eq!(get(&mut g, 1), 10);
        assert_eq!(get(&mut g, 2), 20);
        // 3 starts a generation: 1 and 2 become the older one.
        assert_eq!(get(&mut g, 3), 30);
        // 1 is carried over; 4 fills the generation again, so 2 is dropped.
        assert_eq!(get(&mut g, 1), 10);
        assert_eq!(get(&mut g, 4), 40);
        assert_eq!(get(&mut g, 2), 20);
        assert_eq!(computed, [1, 2, 3, 4, 2]);
    }

    #[test]
    fn remembered_timings_are_the_timing_models() {
        let t = timing();
        let mut memo = TimingMemo::new(4);
        let points = [
            [-0.45, 0.12],
            [-0.5, 0.1],
            [0.0, 0.05],
            [-0.3, -0.1],
            [0.4, 0.3],
        ];
        for _ in 0..3 {
            for (k, &p) in points.iter().enumerate() {
                let q = points[(k + 1) % points.len()];
                assert_eq!(memo.grasp(&t, p), t.grasp(p));
                assert_eq!(memo.push(&t, p, q), t.push(p, q));
                let picked = memo.grasp(&t, p).and_then(|g| t.place(&g, q));
                assert_eq!(picked, t.pick(p, q));
            }
        }
        // Some of those are infeasible (next to the base, or a degenerate sweep), and are
        // remembered as such.
        assert!(t.grasp([0.0, 0.05]).is_err());
        assert!(memo.push(&t, [0.1, 0.1], [0.1, 0.1]).is_err());
    }
}
