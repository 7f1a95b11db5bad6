//! A memo of what the arm's models compute across the tables of an episode, exact: each
//! entry is reused only where the model would compute it again bit for bit.
//!
//! Most of an action mask's cost is the arm's: the timing model's IK and collision check,
//! and Sort-v1's footprints along a push's candidate starts. Most of it repeats from one
//! table to the next, since an action moves only some of the objects:
//! - a pick's grasp side depends on the object's position alone ([`Timing::grasp`]), and a
//!   push's timing on the ends of its sweep alone ([`Timing::push`]): both are keyed on
//!   their inputs' bits;
//! - an arm push plan ([`crate::footprint::plan_arm_push`]) on the object's position, goal
//!   and reference configuration, and is reused while what it read of the rest of the table
//!   still holds ([`ArmPlanReads::hold_for`]).
//!
//! Entries live for two generations: a generation ends when it holds `limit` entries, and
//! an entry found in the older one is carried into the newer, so what the last few tables
//! used stays and the rest is dropped.

use crate::config::Config;
use crate::footprint::{plan_arm_push_reading, ArmPlan, ArmPlanReads};
use crate::push::PushInfeasible;
use crate::robot::timing::{ActionTiming, Grasp, Infeasible, Timing};
use crate::robot::Joints;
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

    /// The entry of `key` if either generation holds one that is `valid`, else `f`'s, which
    /// replaces it.
    fn get_or_compute(&mut self, key: K, valid: impl Fn(&V) -> bool, f: impl FnOnce() -> V) -> V {
        if let Some(v) = self.current.get(&key).filter(|v| valid(v)) {
            return v.clone();
        }
        let v = self
            .previous
            .remove(&key)
            .filter(|v| valid(v))
            .unwrap_or_else(f);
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

/// The result of an arm push plan and what it read of the table.
type ArmPlanned = (Result<ArmPlan, PushInfeasible>, ArmPlanReads);

/// Grasps, push timings and arm push plans of one model (see the module docs).
#[derive(Debug)]
pub struct ArmMemo {
    grasps: Generations<[u64; 2], Result<Grasp, Infeasible>>,
    pushes: Generations<[u64; 4], Result<ActionTiming, Infeasible>>,
    arm_plans: Generations<[u64; 11], ArmPlanned>,
}

impl ArmMemo {
    /// An empty memo whose generations hold `limit` entries of each kind.
    pub fn new(limit: usize) -> ArmMemo {
        ArmMemo {
            grasps: Generations::new(limit),
            pushes: Generations::new(limit),
            arm_plans: Generations::new(limit),
        }
    }

    /// Forgets every entry.
    pub fn clear(&mut self) {
        self.grasps.clear();
        self.pushes.clear();
        self.arm_plans.clear();
    }

    /// [`Timing::grasp`] of the object at `p`.
    pub fn grasp(&mut self, timing: &Timing, p: [f64; 2]) -> Result<Grasp, Infeasible> {
        self.grasps
            .get_or_compute(bits(p), |_| true, || timing.grasp(p))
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
            .get_or_compute([a, b, c, d], |_| true, || timing.push(s, e))
    }

    /// [`crate::footprint::plan_arm_push`] of object `index` of the table `positions` toward
    /// `goal` from `reference`.
    pub fn arm_plan(
        &mut self,
        positions: &[[f64; 2]],
        index: usize,
        goal: [f64; 2],
        config: &Config,
        timing: &Timing,
        reference: &Joints,
    ) -> Result<ArmPlan, PushInfeasible> {
        let plan = |reads: &mut ArmPlanReads| {
            plan_arm_push_reading(positions, index, goal, config, timing, reference, reads)
        };
        let Some(&p) = positions.get(index) else {
            return plan(&mut ArmPlanReads::default());
        };
        let mut key = [0u64; 11];
        key[0] = index as u64;
        key[1..3].copy_from_slice(&bits(p));
        key[3..5].copy_from_slice(&bits(goal));
        for (k, q) in key[5..].iter_mut().zip(reference) {
            *k = q.to_bits();
        }
        self.arm_plans
            .get_or_compute(
                key,
                |(_, reads)| reads.hold_for(positions, config),
                || {
                    let mut reads = ArmPlanReads::default();
                    (plan(&mut reads), reads)
                },
            )
            .0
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
            g.get_or_compute(
                k,
                |_| true,
                || {
                    computed.push(k);
                    10 * k
                },
            )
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
        let mut memo = ArmMemo::new(4);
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

    #[test]
    fn an_arm_plan_is_reused_only_while_what_it_read_holds() {
        use crate::footprint::plan_arm_push;
        use crate::scene::Scene;
        use rand::SeedableRng;
        let config = Config::from_toml_str(include_str!("../../../configs/v1.toml")).unwrap();
        let t = Timing::new(Ur5::embedded(), config.timing.clone()).unwrap();
        let home = t.home();
        let mut memo = ArmMemo::new(64);
        let (mut same, mut changed) = (0, 0);
        for seed in 0..4 {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            let scene = Scene::sample(&config.scene, 6, &mut rng).unwrap();
            for i in 0..6 {
                let goal = scene.goal_of(i);
                let plan = |positions: &[[f64; 2]], memo: &mut ArmMemo| {
                    let remembered = memo.arm_plan(positions, i, goal, &config, &t, &home);
                    let fresh = plan_arm_push(positions, i, goal, &config, &t, &home);
                    assert_eq!(remembered, fresh, "seed {seed}, object {i}");
                    fresh
                };
                let first = plan(&scene.positions, &mut memo);
                let Ok(first) = first else { continue };
                // Another object nudged: mostly the same plan, remembered.
                let j = (i + 1) % 6;
                let mut moved = scene.positions.clone();
                moved[j] = [moved[j][0], moved[j][1] + 1e-6];
                same += usize::from(plan(&moved, &mut memo) == Ok(first.clone()));
                // Another object on the start the plan took: the remembered plan no longer
                // holds, and a stale one would differ from the fresh.
                moved[j] = first.sweep.start;
                changed += usize::from(plan(&moved, &mut memo) != Ok(first));
            }
        }
        assert!(
            same > 0 && changed > 0,
            "{same} the same, {changed} changed"
        );
    }
}
