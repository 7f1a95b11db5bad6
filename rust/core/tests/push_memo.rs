//! The memo of push outcomes is exact: a push's result depends on the table only through
//! the objects that entered the simulation and the influence zone it reports, and planners
//! decide bit-identically with the memo and without it, on any number of threads.

use forearm_push_core::config::Config;
use forearm_push_core::execute::Planar;
use forearm_push_core::planner::{Planner, PlannerKind};
use forearm_push_core::push::PushPlan;
use forearm_push_core::push_memo::PushMemo;
use forearm_push_core::robot::timing::Timing;
use forearm_push_core::robot::Ur5;
use forearm_push_core::scene::{dist, on_table, Scene};
use forearm_push_core::task::{Action, ActionKind, Model, Plan, Status, Task};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;

/// Sort-v0 (the default config) or Sort-v1 (configs/v1.toml), `n` objects.
fn model(v1: bool, n: usize) -> Arc<Model> {
    let mut config = if v1 {
        let text = include_str!("../../../configs/v1.toml");
        Config::from_toml_str(text).unwrap()
    } else {
        Config::default()
    };
    config.scene.n_objects = [n, n];
    let timing = Timing::new(Ur5::embedded(), config.timing.clone()).unwrap();
    Arc::new(Model { config, timing })
}

fn bits(positions: &[[f64; 2]]) -> Vec<u64> {
    positions.iter().flatten().map(|v| v.to_bits()).collect()
}

/// A point on the table, off the base, at least a diameter from every object but `skip`,
/// outside the push's influence zone and `gap` from it at most along one side (`None`: any
/// distance); `None` if none was found.
#[allow(clippy::too_many_arguments)]
fn free_point(
    model: &Model,
    positions: &[[f64; 2]],
    skip: usize,
    sweep: &PushPlan,
    outside: impl Fn([f64; 2]) -> bool,
    near: Option<[f64; 2]>,
    rng: &mut ChaCha8Rng,
) -> Option<[f64; 2]> {
    let cfg = &model.config;
    let r = cfg.scene.object_radius;
    for _ in 0..2000 {
        let q = match near {
            // Within a few millimetres of a given point, to test the zone's edges.
            Some(c) => [
                c[0] + rng.random_range(-0.004..0.004),
                c[1] + rng.random_range(-0.004..0.004),
            ],
            None => [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)],
        };
        let free = on_table(&cfg.scene, q)
            && dist(q, [0.0, 0.0]) > cfg.robot.base_radius + r
            && positions
                .iter()
                .enumerate()
                .all(|(k, &p)| k == skip || dist(p, q) > 2.0 * r);
        if free && outside(q) && sweep.length() > 0.0 {
            return Some(q);
        }
    }
    None
}

/// The valid pushes of the task's current table, with their plans.
fn pushes(task: &mut Task) -> Vec<(Action, Plan)> {
    (0..task.scene().len())
        .filter_map(|object| {
            let a = Action {
                kind: ActionKind::Push,
                object,
            };
            task.plan(a).ok().map(|p| (a, p))
        })
        .collect()
}

/// Moving objects that never entered a push's simulation to anywhere outside its zone,
/// even just outside it, changes nothing else the push does; the memo answers for those
/// tables with the simulation's own result.
fn zone_holds_the_dependence(v1: bool, seeds: u64) {
    let mut checked = 0;
    for n in [3, 6, 10] {
        let m = model(v1, n);
        let mut task = Task::new(m.clone());
        let mut engine = Planar::new(&m.config, m.timing.robot());
        let mut rng = ChaCha8Rng::seed_from_u64(n as u64);
        for seed in 0..seeds {
            task.reset(Some(seed)).unwrap();
            let scene = task.scene().clone();
            for (a, plan) in pushes(&mut task) {
                let Plan::Push { sweep, .. } = &plan else {
                    unreachable!()
                };
                let (after, read) = engine.execute_traced(&scene, a, &plan);
                let read = read.expect("a push reports what it read");
                let mut memo = PushMemo::new();
                memo.insert(sweep, &scene.positions, &after, read);
                let outside = |q: [f64; 2]| !read.zone_holds(q, sweep, 2e-6);
                let standing: Vec<usize> = (0..n).filter(|&j| !read.entered(j)).collect();
                // Every standing object outside the zone moved at once, then one put just
                // outside an edge of the zone.
                let [u0, u1, v0, v1] = read.zone;
                let (uc, vc) = (0.5 * (u0 + u1), 0.5 * (v0 + v1));
                let [dx, dy] = sweep.dir;
                let at = |u: f64, v: f64| {
                    [
                        sweep.start[0] + u * dx - v * dy,
                        sweep.start[1] + u * dy + v * dx,
                    ]
                };
                let edges = [at(u1, vc), at(u0, vc), at(uc, v1), at(uc, v0)];
                let mut trials: Vec<Vec<[f64; 2]>> = Vec::new();
                let mut moved = scene.positions.clone();
                for &j in standing.iter().filter(|&&j| outside(scene.positions[j])) {
                    if let Some(q) = free_point(&m, &moved, j, sweep, outside, None, &mut rng) {
                        moved[j] = q;
                    }
                }
                trials.push(moved);
                for (k, &j) in standing.iter().enumerate() {
                    if !outside(scene.positions[j]) {
                        continue;
                    }
                    let edge = Some(edges[k % 4]);
                    let mut moved = scene.positions.clone();
                    if let Some(q) = free_point(&m, &moved, j, sweep, outside, edge, &mut rng) {
                        moved[j] = q;
                        trials.push(moved);
                    }
                }
                for table in trials {
                    let changed = Scene {
                        positions: table.clone(),
                        ..scene.clone()
                    };
                    let (again, _) = engine.execute_traced(&changed, a, &plan);
                    let expected: Vec<[f64; 2]> = (0..n)
                        .map(|j| if read.entered(j) { after[j] } else { table[j] })
                        .collect();
                    assert_eq!(bits(&again), bits(&expected), "v1 {v1} n {n} seed {seed}");
                    let recalled = memo.get(&table, sweep).expect("the memo holds it");
                    assert_eq!(bits(&recalled), bits(&again));
                    checked += 1;
                }
            }
        }
    }
    assert!(checked > 100, "only {checked} tables checked");
}

#[test]
fn zone_holds_the_dependence_v0() {
    zone_holds_the_dependence(false, 12);
}

#[test]
fn zone_holds_the_dependence_v1() {
    zone_holds_the_dependence(true, 4);
}

/// Whole episodes of `kind` from `seeds`, the planner with the memo and one without
/// deciding every state; every prediction of every action of every visited state is also
/// compared, through the memo and without it. Returns the memo's hits.
fn episodes_agree(v1: bool, kind: PlannerKind, ns: &[usize], seeds: u64) -> u64 {
    let mut hits = 0;
    for &n in ns {
        let m = model(v1, n);
        let mut env = Task::new(m.clone());
        let mut with = Planner::new(m.clone(), kind, 7).unwrap();
        let mut without = Planner::new(m.clone(), kind, 7).unwrap();
        without.set_memo(false);
        let mut remembering = Task::new(m.clone());
        remembering.set_push_memo(true);
        let mut fresh = Task::new(m.clone());
        let mut obs = vec![0.0f32; env.obs_len()];
        for seed in 0..seeds {
            env.reset(Some(seed)).unwrap();
            loop {
                let state = env.get_state();
                remembering.set_state(state.clone()).unwrap();
                fresh.set_state(state).unwrap();
                let actions: Vec<Action> = (0..env.n_actions() as i64)
                    .map(|i| env.decode(i).unwrap())
                    .collect();
                let recalled = remembering.predict_all(&actions);
                for (a, r) in actions.iter().zip(&recalled) {
                    let f = fresh.predict(*a);
                    assert_eq!(bits(&r.positions), bits(&f.positions));
                    assert_eq!(r, &f);
                }
                env.write_obs(&mut obs);
                let a = with.decide(&obs).unwrap();
                assert_eq!(
                    a,
                    without.decide(&obs).unwrap(),
                    "v1 {v1} n {n} seed {seed}"
                );
                let Some(a) = a else { break };
                let r = env.step(a as i64).unwrap();
                if r.status != Status::Running || r.truncated {
                    break;
                }
            }
        }
        let (h, m) = with.memo_stats().unwrap();
        // The saving the memo makes (run with --nocapture to see it).
        eprintln!(
            "v1 {v1} {kind:?} n {n}: {h} of {} pushes from the memo ({:.0} %)",
            h + m,
            100.0 * h as f64 / (h + m).max(1) as f64
        );
        hits += h + remembering.push_memo_stats().unwrap().0;
        assert_eq!(without.memo_stats(), None);
    }
    hits
}

#[test]
fn greedy_episodes_agree_v0() {
    let hits = episodes_agree(false, PlannerKind::Greedy, &[3, 5, 8, 10], 6);
    assert!(hits > 0, "the memo was never used");
}

#[test]
fn lookahead_episodes_agree_v0() {
    let kind = PlannerKind::Lookahead { depth: 2, beam: 3 };
    let hits = episodes_agree(false, kind, &[3, 6, 10], 3);
    assert!(hits > 0, "the memo was never used");
}

#[test]
fn episodes_agree_v1() {
    let greedy = episodes_agree(true, PlannerKind::Greedy, &[3, 6, 10], 2);
    let kind = PlannerKind::Lookahead { depth: 2, beam: 3 };
    let lookahead = episodes_agree(true, kind, &[3, 5], 1);
    assert!(greedy > 0 && lookahead > 0, "the memo was never used");
}

/// A decision is the same on one thread and on two, its pushes simulated in parallel,
/// inside a pool of either size.
#[test]
fn decisions_do_not_depend_on_threads() {
    let m = model(false, 8);
    let mut env = Task::new(m.clone());
    let mut obs = vec![0.0f32; env.obs_len()];
    for kind in [
        PlannerKind::Greedy,
        PlannerKind::TimeAwareGreedy,
        PlannerKind::Lookahead { depth: 2, beam: 3 },
    ] {
        let decide = |threads: usize, obs: &[f32]| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let mut planner = Planner::new(m.clone(), kind, 3).unwrap();
            planner.set_memo(false);
            pool.install(|| planner.decide(obs).unwrap())
        };
        for seed in 0..3 {
            env.reset(Some(seed)).unwrap();
            env.write_obs(&mut obs);
            assert_eq!(decide(1, &obs), decide(2, &obs), "{kind:?} seed {seed}");
        }
    }
}
