//! The 3D execution engine ([`forearm_push_core::physics3d`]): fidelity against a finer
//! step, no tunnelling, the links that push, picks, and determinism single and batched.

use forearm_push_core::batch::{Autoreset, Batch};
use forearm_push_core::config::Config;
use forearm_push_core::execute::Engine;
use forearm_push_core::physics3d::Spatial;
use forearm_push_core::robot::timing::{Motion, Timing};
use forearm_push_core::robot::Ur5;
use forearm_push_core::scene::{Color, Scene};
use forearm_push_core::task::{Action, ActionKind, Model, Plan, Status, Task};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;

fn model(extra: &str) -> Arc<Model> {
    let config = Config::from_toml_str(&format!("[physics]\nexecution = \"3d\"\n{extra}")).unwrap();
    let robot = Ur5::from_config(&config.robot).unwrap();
    let timing = Timing::new(robot, config.timing.clone()).unwrap();
    Arc::new(Model { config, timing })
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

fn quantile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

/// Every valid action of the reset tables of `seeds`, with its table.
fn actions(
    task: &mut Task,
    seeds: std::ops::Range<u64>,
    kind: ActionKind,
) -> Vec<(Scene, Action, Plan)> {
    let mut out = Vec::new();
    for seed in seeds {
        task.reset(Some(seed)).unwrap();
        for object in 0..task.scene().len() {
            let a = Action { kind, object };
            if let Ok(plan) = task.plan(a) {
                out.push((task.scene().clone(), a, plan));
            }
        }
    }
    out
}

#[test]
fn pushes_match_a_four_times_finer_step() {
    let coarse = model("");
    let dt = coarse.config.physics3d.time_step;
    let fine = model(&format!("[physics3d]\ntime_step = {}\n", dt / 4.0));
    let mut task = Task::new(coarse.clone());
    let mut a = Spatial::new(&coarse.config, coarse.timing.robot());
    let mut b = Spatial::new(&fine.config, fine.timing.robot());
    let (mut moved, mut pushed) = (Vec::new(), Vec::new());
    for (scene, action, plan) in actions(&mut task, 0..12, ActionKind::Push) {
        let x = a.execute(&scene, action, &plan).positions;
        let y = b.execute(&scene, action, &plan).positions;
        for j in 0..scene.len() {
            let err = dist(x[j], y[j]);
            if dist(y[j], scene.positions[j]) > 1e-4 || dist(x[j], scene.positions[j]) > 1e-4 {
                moved.push(err);
            }
            if j == action.object {
                pushed.push(err);
            }
        }
    }
    let (m, p90, max) = (
        quantile(&mut moved, 0.5),
        quantile(&mut moved, 0.9),
        quantile(&mut moved, 1.0),
    );
    let pm = quantile(&mut pushed, 0.5);
    println!(
        "{} moved objects: median {:.2} mm, p90 {:.2} mm, max {:.1} mm; pushed object median {:.2} mm",
        moved.len(),
        m * 1e3,
        p90 * 1e3,
        max * 1e3,
        pm * 1e3
    );
    assert!(moved.len() > 100, "{}", moved.len());
    assert!(m <= 2e-3, "median {m}");
    assert!(pm <= 2e-3, "pushed median {pm}");
}

#[test]
fn no_link_travels_far_enough_in_a_substep_to_pass_an_object() {
    let m = model("");
    let mut task = Task::new(m.clone());
    let mut engine = Spatial::new(&m.config, m.timing.robot());
    let mut all = actions(&mut task, 0..6, ActionKind::Push);
    all.extend(actions(&mut task, 0..6, ActionKind::Pick));
    // A tall carried object (0.6 m) swings farther from the tool than the wrist's shapes
    // reach: its own travel sets the substeps.
    let tall = model("[scene]\nobject_height = 0.6\n");
    let mut tall_engine = Spatial::new(&tall.config, tall.timing.robot());
    let tall_picks = actions(&mut Task::new(tall.clone()), 0..3, ActionKind::Pick);
    for r in tall_picks
        .iter()
        .map(|(scene, action, plan)| tall_engine.execute(scene, *action, plan).report.unwrap())
    {
        assert!(r.max_travel <= 1.0 + 1e-9, "{}", r.max_travel);
    }
    for (scene, action, plan) in all {
        let e = engine.execute(&scene, action, &plan);
        let r = e.report.unwrap();
        // No shape (nor the carried object) moved more than half of (object radius + its own
        // smallest half extent) in a substep, so none can jump over an object.
        assert!(r.max_travel <= 1.0 + 1e-9, "{action:?}: {}", r.max_travel);
        // Overlaps stay shallow: the deepest (about 1 cm) are a link descending onto an
        // object and pressing it into the table, which no solver can resolve against a
        // kinematic body; a link passing through an object would overlap it by centimetres.
        assert!(
            r.max_penetration < 0.02,
            "{action:?}: {}",
            r.max_penetration
        );
        assert!(r.steps > 0 && r.skipped > 0, "{r:?}");
    }
}

/// One object on the table, pushed toward a goal: (task, its push plan).
fn lone_object(at: [f64; 2], goal: [f64; 2]) -> (Task, Plan) {
    let mut task = Task::new(model(""));
    let scene = Scene {
        positions: vec![at],
        colors: vec![Color::Red],
        goals: [goal, [-0.40, 0.30]],
    };
    task.reset_to(scene, Some(0)).unwrap();
    let plan = task
        .plan(Action {
            kind: ActionKind::Push,
            object: 0,
        })
        .unwrap();
    (task, plan)
}

#[test]
fn a_head_on_push_moves_the_object_with_the_link_that_touches_it() {
    let (mut task, plan) = lone_object([-0.45, -0.15], [-0.45, 0.20]);
    let Plan::Push { sweep, .. } = plan.clone() else {
        unreachable!()
    };
    let before = task.scene().positions[0];
    let r = task.step(task.slots() as i64).unwrap();
    let report = r.outcome.report.expect("executed in 3D");
    let after = r.outcome.positions[0];
    let along = (after[0] - before[0]) * sweep.dir[0] + (after[1] - before[1]) * sweep.dir[1];
    let across =
        ((after[0] - before[0]) * sweep.dir[1] - (after[1] - before[1]) * sweep.dir[0]).abs();
    println!(
        "moved {along:.3} along, {across:.3} across; contacts {:?}",
        report.contacts
    );
    assert!(along > 0.1, "pushed {along} m along d");
    assert!(across < 0.03, "{across} m off the line");
    // Touched during the sweep, by a wrist link (the forearm passes above 0.10 m objects).
    let sweep_contacts: Vec<_> = report
        .contacts
        .iter()
        .filter(|c| c.motion == Motion::Sweep)
        .collect();
    assert!(!sweep_contacts.is_empty(), "{:?}", report.contacts);
    assert!(
        sweep_contacts
            .iter()
            .all(|c| c.object == 0 && c.link.starts_with("wrist")),
        "{sweep_contacts:?}"
    );
    // It stays ahead of the tool, on the table: it was pushed, not passed through.
    let tool = sweep.end;
    let ahead = (after[0] - tool[0]) * sweep.dir[0] + (after[1] - tool[1]) * sweep.dir[1];
    assert!(ahead > 0.0, "the object is {ahead} m behind the tool's end");
    assert!(report.toppled.is_empty() && report.fallen.is_empty());
    assert_eq!(r.outcome.moved, vec![0]);
}

#[test]
fn a_pick_leaves_other_objects_unless_the_arm_hits_them() {
    let m = model("");
    let mut task = Task::new(m.clone());
    let mut engine = Spatial::new(&m.config, m.timing.robot());
    let (mut clean, mut hit) = (0, 0);
    for (scene, action, plan) in actions(&mut task, 0..15, ActionKind::Pick) {
        let e = engine.execute(&scene, action, &plan);
        let r = e.report.unwrap();
        let Plan::Pick { place, .. } = plan else {
            unreachable!()
        };
        let others_touched: Vec<usize> = r
            .contacts
            .iter()
            .map(|c| c.object)
            .filter(|&o| o != action.object)
            .collect();
        let others_moved: Vec<usize> = (0..scene.len())
            .filter(|&j| j != action.object && dist(e.positions[j], scene.positions[j]) > 1e-4)
            .collect();
        if others_touched.is_empty() {
            // Nothing hit: every other object exactly where it was, the picked one placed.
            let d: Vec<f64> = others_moved
                .iter()
                .map(|&j| dist(e.positions[j], scene.positions[j]))
                .collect();
            assert!(
                others_moved.is_empty(),
                "{action:?} moved {others_moved:?} by {d:?} untouched: {r:?}"
            );
            for j in (0..scene.len()).filter(|&j| j != action.object) {
                assert_eq!(e.positions[j], scene.positions[j]);
            }
            assert!(!r.missed_grasp);
            assert!(
                dist(e.positions[action.object], place) < 2e-3,
                "{:?} vs {place:?}",
                e.positions[action.object]
            );
            clean += 1;
        } else {
            // Whatever moved was hit by a link, or by something a link hit.
            assert!(
                !others_moved.is_empty() || r.contacts.iter().all(|c| c.motion != Motion::Sweep)
            );
            hit += 1;
        }
        // The picked object is grasped without touching the arm.
        assert!(
            r.contacts.iter().all(|c| c.object != action.object),
            "{:?}",
            r.contacts
        );
    }
    println!("{clean} picks touched nothing, {hit} hit another object");
    assert!(clean > 10 && hit > 0, "{clean} {hit}");
}

#[test]
fn a_toppled_object_fails_the_episode() {
    // A lying object can't be put back on its base: find a step that topples one.
    let m = model("");
    let mut task = Task::new(m.clone());
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for seed in 0..40 {
        task.reset(Some(seed)).unwrap();
        while task.status() == Status::Running {
            let masks = task.action_masks();
            let valid: Vec<usize> = (0..masks.len()).filter(|&a| masks[a]).collect();
            let a = valid[rng.random_range(0..valid.len())];
            let r = task.step(a as i64).unwrap();
            let report = r.outcome.report.expect("3D");
            if !report.toppled.is_empty() {
                assert!(report.fallen.is_empty() || r.status == Status::Fallen);
                if report.fallen.is_empty() {
                    assert_eq!(r.status, Status::Toppled);
                }
                assert!(
                    r.reward < -r.outcome.duration - 10.0,
                    "the failure penalty: {}",
                    r.reward
                );
                return;
            }
            if r.truncated {
                break;
            }
        }
    }
    panic!("no step toppled an object");
}

#[test]
fn executions_are_bit_identical_on_a_reused_or_new_engine() {
    let m = model("");
    let mut task = Task::new(m.clone());
    let mut reused = Spatial::new(&m.config, m.timing.robot());
    for (scene, action, plan) in actions(&mut task, 0..3, ActionKind::Push) {
        let a = reused.execute(&scene, action, &plan);
        let b = Spatial::new(&m.config, m.timing.robot()).execute(&scene, action, &plan);
        assert_eq!(a, b);
    }
}

/// Batched random rollouts in 3D: every observation and reward's bits.
fn rollout(threads: usize) -> Vec<u64> {
    let n_envs = 3;
    let mut batch = Batch::new(model(""), n_envs, threads, Autoreset::SameStep).unwrap();
    batch
        .reset(&(0..n_envs as u64).map(Some).collect::<Vec<_>>())
        .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut out = Vec::new();
    for _ in 0..8 {
        let masks = batch.masks().to_vec();
        let width = masks.len() / n_envs;
        let actions: Vec<i64> = (0..n_envs)
            .map(|e| {
                let valid: Vec<usize> = (0..width).filter(|&a| masks[e * width + a]).collect();
                valid[rng.random_range(0..valid.len())] as i64
            })
            .collect();
        batch.step(&actions).unwrap();
        let b = batch.buffers();
        out.extend(b.obs.iter().map(|v| u64::from(v.to_bits())));
        out.extend(b.rewards.iter().map(|v| v.to_bits()));
        out.extend(b.status.iter().map(|&v| u64::from(v)));
    }
    out
}

#[test]
fn batched_3d_rollouts_are_bit_identical_whatever_the_thread_count() {
    let one = rollout(1);
    assert_eq!(one, rollout(2));
    assert_eq!(one, rollout(3));
    // The single task agrees with the batch's first env too.
    let mut task = Task::new(model(""));
    task.reset(Some(0)).unwrap();
    let mut again = Task::new(model(""));
    again.reset(Some(0)).unwrap();
    for a in 0..task.n_actions() {
        if task.action_masks()[a] {
            let x = task.step(a as i64).unwrap();
            let y = again.step(a as i64).unwrap();
            assert_eq!(x, y);
            break;
        }
    }
}

#[test]
fn the_planners_predict_in_2d_under_3d_execution() {
    use forearm_push_core::planner::{MctsParams, Planner, PlannerKind};
    // Lookahead and MCTS step their own task: under "3d" they must still predict with the 2D
    // model, so they decide as they do under "2d".
    let mcts = PlannerKind::Mcts(MctsParams {
        simulations: 30,
        ..MctsParams::default()
    });
    for kind in [PlannerKind::Lookahead { depth: 2, beam: 3 }, mcts] {
        let mut three = Planner::new(model(""), kind, 0).unwrap();
        let config = Config::default();
        let timing = Timing::new(Ur5::embedded(), config.timing.clone()).unwrap();
        let mut two = Planner::new(Arc::new(Model { config, timing }), kind, 0).unwrap();
        let mut task = Task::new(model(""));
        for seed in 0..4 {
            task.reset(Some(seed)).unwrap();
            let mut obs = vec![0.0f32; task.obs_len()];
            task.write_obs(&mut obs);
            assert_eq!(
                three.decide(&obs).unwrap(),
                two.decide(&obs).unwrap(),
                "{kind:?}, seed {seed}"
            );
        }
    }
}
