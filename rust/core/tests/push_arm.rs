//! The v1 push (`push.model = "arm"`): the pusher is the arm's band-clipped footprint along
//! its IK-tracked sweep, held to v0's bars (`push_physics.rs`): overlap with the pusher under
//! 1 mm, final positions within 2 mm (mean) of the same push at a 10x finer step, the median
//! and the pushed object's median tight. Run with `--nocapture` to see the distributions.
//!
//! In v1's pose (the paper's: the wrist cluster pushes) they hold: a mean of 1.9 mm against
//! the finer step (80 pushes of the reset states of seeds 0..30) and a deepest overlap of
//! 0.8 mm at most (238 pushes of seeds 0..40). The slanted pose v1 had before the sweep-pose
//! search screened in 3D (tool 0.03 m up, the forearm in the band) missed both: a mean of
//! 3.1 mm and a median overlap of 1.4 mm, as the links turning relative to each other along
//! the sweep squeezed the objects caught between their slices.

use forearm_push_core::config::{Config, PushModel};
use forearm_push_core::footprint::Footprint;
use forearm_push_core::physics::{PushOutcome, PushSim};
use forearm_push_core::robot::timing::Timing;
use forearm_push_core::robot::trajectory::Segment;
use forearm_push_core::robot::Ur5;
use forearm_push_core::task::{Action, ActionKind, Invalid, Model, Plan, Task};
use std::sync::Arc;

mod common;
use common::{quantile, Errors};

/// Sort-v1's config: the arm's footprint in the chosen sweep pose.
fn arm_config() -> Config {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/v1.toml");
    let config = Config::from_file(&path).unwrap();
    assert_eq!(config.push.model, PushModel::Arm);
    config
}

fn model(config: Config) -> Arc<Model> {
    let timing = Timing::new(Ur5::embedded(), config.timing.clone()).unwrap();
    Arc::new(Model { config, timing })
}

/// A feasible arm push of a reset state: the centres, the pushed object, its sweep line
/// and its timed sweep segment.
struct ArmPush {
    positions: Vec<[f64; 2]>,
    index: usize,
    plan: forearm_push_core::push::PushPlan,
    sweep: Segment,
}

/// The feasible pushes of the reset states of seeds `0..seeds`.
fn reset_pushes(model: &Arc<Model>, seeds: u64) -> Vec<ArmPush> {
    let mut task = Task::new(Arc::clone(model));
    let mut out = Vec::new();
    for seed in 0..seeds {
        task.reset(Some(seed)).unwrap();
        for object in 0..task.scene().len() {
            let action = Action {
                kind: ActionKind::Push,
                object,
            };
            if let Ok(Plan::Push { sweep, timing }) = task.plan(action) {
                let segment = timing.sweep().expect("a push has a sweep").clone();
                out.push(ArmPush {
                    positions: task.scene().positions.clone(),
                    index: object,
                    plan: sweep,
                    sweep: segment,
                });
            }
        }
    }
    out
}

/// Simulates `p` with `sim` (built from `m`'s config or a variant of it) into `out`.
fn simulate(sim: &mut PushSim, m: &Model, p: &ArmPush, out: &mut Vec<[f64; 2]>) -> PushOutcome {
    let (band, speed) = (
        m.config.scene.object_height,
        m.config.timing.cartesian_speed,
    );
    sim.simulate_arm(
        &p.positions,
        &p.plan,
        &p.sweep,
        m.timing.robot(),
        band,
        speed,
        out,
    )
}

#[test]
fn arm_pushes_exist_and_the_pushed_object_moves() {
    let m = model(arm_config());
    let pushes = reset_pushes(&m, 20);
    let mut sim = PushSim::new(&m.config);
    let mut out = Vec::new();
    let mut moved = 0;
    for p in &pushes {
        let o = simulate(&mut sim, &m, p, &mut out);
        moved += o.is_moved(p.index) as usize;
    }
    println!(
        "{} feasible arm pushes, {moved} move their object",
        pushes.len()
    );
    assert!(pushes.len() >= 20, "{} pushes", pushes.len());
    // The planned start leaves the object ahead of the footprint, and the sweep reaches it.
    assert!(
        moved * 10 >= pushes.len() * 9,
        "{moved} of {}",
        pushes.len()
    );
}

#[test]
fn no_object_overlaps_the_arm_by_more_than_a_millimetre() {
    let m = model(arm_config());
    let mut sim = PushSim::new(&m.config);
    let mut out = Vec::new();
    let mut depths = Vec::new();
    for p in &reset_pushes(&m, 40) {
        let o = simulate(&mut sim, &m, p, &mut out);
        depths.push(o.max_penetration);
    }
    let n = depths.len();
    println!(
        "deepest arm-object overlap per push, {n} pushes: median {:.3} mm, p75 {:.3}, p90 \
         {:.3}, max {:.3}",
        quantile(&mut depths, 0.5) * 1e3,
        quantile(&mut depths, 0.75) * 1e3,
        quantile(&mut depths, 0.9) * 1e3,
        quantile(&mut depths, 1.0) * 1e3,
    );
    assert!(quantile(&mut depths, 1.0) < 1e-3);
}

/// As v0's `final_positions_match_a_ten_times_finer_step`, with the arm's footprint.
#[test]
fn arm_final_positions_match_a_ten_times_finer_step() {
    let m = model(arm_config());
    let mut fine_config = m.config.clone();
    fine_config.physics.dt /= 10.0;
    let mut sim = PushSim::new(&m.config);
    let mut fine = PushSim::new(&fine_config);
    let (mut out, mut fine_out) = (Vec::new(), Vec::new());
    let mut errors = Errors::default();
    for p in reset_pushes(&m, 30).iter().take(80) {
        simulate(&mut sim, &m, p, &mut out);
        simulate(&mut fine, &m, p, &mut fine_out);
        errors.add(&out, &fine_out, p.index);
    }
    let mean = errors.mean();
    println!("arm: {}", errors.summary());
    assert!(mean < 2e-3, "mean error {} mm", mean * 1e3);
    assert!(quantile(&mut errors.all, 0.5) < 1e-3);
    assert!(quantile(&mut errors.pushed, 0.5) < 1.5e-3);
}

#[test]
fn arm_pushes_are_deterministic_on_a_reused_simulator() {
    let m = model(arm_config());
    let mut reused = PushSim::new(&m.config);
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for p in reset_pushes(&m, 10) {
        let x = simulate(&mut reused, &m, &p, &mut a);
        let y = simulate(&mut PushSim::new(&m.config), &m, &p, &mut b);
        assert_eq!(x, y);
        assert_eq!(a, b);
    }
}

/// The plan's clearance holds for the arm as it executes: at the start of every valid
/// push's timed sweep, the footprint of the configuration there, scaled by the clearance
/// factor about its centre, overlaps no object and not the base (the plan's start rule,
/// recomputed from the executed trajectory). Planned on the IK branch nearest home alone,
/// about a quarter of the sweeps of the slanted pose v1 had before started on another
/// branch, whose footprint the plan had never checked.
#[test]
fn the_executed_arm_clears_the_objects_at_the_start_of_its_sweep() {
    let config = arm_config();
    let m = model(config.clone());
    let robot = m.timing.robot();
    let band = config.scene.object_height;
    let (r, base) = (config.scene.object_radius, config.robot.base_radius);
    let mut task = Task::new(Arc::clone(&m));
    let (mut valid, mut replanned) = (0, 0);
    for seed in 0..40 {
        task.reset(Some(seed)).unwrap();
        for object in 0..task.scene().len() {
            let action = Action {
                kind: ActionKind::Push,
                object,
            };
            let plan = task.plan(action);
            if matches!(plan, Err(Invalid::BranchMismatch(_))) {
                replanned += 1;
            }
            let Ok(Plan::Push { sweep, timing }) = plan else {
                continue;
            };
            valid += 1;
            let q = timing.sweep().expect("a push has a sweep").config_at(0.0);
            let start = Footprint::of(robot, &q, band);
            let [u0, u1, v0, v1] = start.bounds(sweep.start, sweep.dir).expect("it reaches");
            let (uc, vc) = (0.5 * (u0 + u1), 0.5 * (v0 + v1));
            let d = sweep.dir;
            let centre = [
                sweep.start[0] + uc * d[0] - vc * d[1],
                sweep.start[1] + uc * d[1] + vc * d[0],
            ];
            let copy = start.scaled(centre, config.push.clearance_scale);
            assert!(
                copy.signed_distance([0.0, 0.0]) > base,
                "seed {seed} push {object}"
            );
            for (j, &p) in task.scene().positions.iter().enumerate() {
                let gap = copy.signed_distance(p) - r;
                assert!(
                    gap > 0.0,
                    "seed {seed} push {object}: object {j} at {gap} m"
                );
            }
        }
    }
    println!("{valid} valid pushes, {replanned} masked: no plan on the branch it executes");
    assert!(valid >= 100, "{valid}");
}
