//! The 3D execution engine: fidelity, contacts, picks, determinism.

use forearm_push_core::config::Config;
use forearm_push_core::execute::{Engine, Planar};
use forearm_push_core::physics3d::Spatial;
use forearm_push_core::robot::timing::Timing;
use forearm_push_core::robot::Ur5;
use forearm_push_core::task::{Action, ActionKind, Model, Plan, Task};
use std::sync::Arc;

fn model(extra: &str) -> Arc<Model> {
    let config = Config::from_toml_str(&format!("[physics]\nexecution = \"3d\"\n{extra}")).unwrap();
    let timing = Timing::new(Ur5::from_config(&config.robot).unwrap(), config.timing.clone()).unwrap();
    Arc::new(Model { config, timing })
}

#[test]
fn explore() {
    let m = model("");
    let mut task = Task::new(m.clone());
    let mut spatial = Spatial::new(&m.config, m.timing.robot());
    let mut planar = Planar::new(&m.config);
    let mut total = std::time::Duration::ZERO;
    let mut count = 0;
    for seed in 0..20u64 {
        task.reset(Some(seed)).unwrap();
        let n = task.scene().len();
        for i in 0..n {
            for kind in [ActionKind::Push, ActionKind::Pick] {
                let a = Action { kind, object: i };
                let Ok(plan) = task.plan(a) else { continue };
                let scene = task.scene().clone();
                let t0 = std::time::Instant::now();
                let e3 = spatial.execute(&scene, a, &plan);
                total += t0.elapsed();
                count += 1;
                let e2 = planar.execute(&scene, a, &plan);
                let r = e3.report.unwrap();
                let err: Vec<f64> = e3.positions.iter().zip(&e2.positions).map(|(p, q)| ((p[0]-q[0]).hypot(p[1]-q[1])*1000.0).round()).collect();
                let links: Vec<String> = r.contacts.iter().map(|c| format!("{}:{}:{:?}", c.link, c.object, c.motion)).collect();
                if seed < 3 || !r.toppled.is_empty() {
                println!("seed {seed} n {n} {kind:?} {i} dur {:.1} steps {} skipped {} travel {:.4} pen {:.4} topp {:?} fall {:?} miss {} err_mm {:?} {:?} {}", plan.duration(), r.steps, r.skipped, r.max_travel, r.max_penetration, r.toppled, r.fallen, r.missed_grasp, err, links, t0.elapsed().as_secs_f64()*1e3);
                }
                let _ = matches!(plan, Plan::Pick { .. });
            }
        }
    }
    println!("mean {:.2} ms over {count}", total.as_secs_f64() * 1e3 / count as f64);
}
#[test]
fn explore_fidelity() {
    let dt: f64 = std::env::var("DT").map(|v| v.parse().unwrap()).unwrap_or(0.02);
    let it: usize = std::env::var("IT").map(|v| v.parse().unwrap()).unwrap_or(4);
    let m = model(&format!("[physics3d]\ntime_step = {dt}\nsolver_substeps = {it}\n"));
    let fine = model(&format!("[physics3d]\ntime_step = {}\nsolver_substeps = {it}\n", dt / 4.0));
    let mut task = Task::new(m.clone());
    let mut a3 = Spatial::new(&m.config, m.timing.robot());
    let mut f3 = Spatial::new(&fine.config, fine.timing.robot());
    let mut errs = Vec::new();
    let mut moved_errs = Vec::new();
    let mut total = std::time::Duration::ZERO;
    let mut count = 0;
    for seed in 0..30u64 {
        task.reset(Some(seed)).unwrap();
        let n = task.scene().len();
        for i in 0..n {
            let a = Action { kind: ActionKind::Push, object: i };
            let Ok(plan) = task.plan(a) else { continue };
            let scene = task.scene().clone();
            let t0 = std::time::Instant::now();
            let e = a3.execute(&scene, a, &plan);
            total += t0.elapsed();
            count += 1;
            let f = f3.execute(&scene, a, &plan);
            for j in 0..n {
                let d = (e.positions[j][0] - f.positions[j][0]).hypot(e.positions[j][1] - f.positions[j][1]);
                let mv = (f.positions[j][0] - scene.positions[j][0]).hypot(f.positions[j][1] - scene.positions[j][1]);
                errs.push(d);
                if mv > 1e-4 { moved_errs.push(d); }
                if d > 0.01 { println!("seed {seed} push {i} obj {j} err {:.1} mm moved {:.1} mm topp {:?}/{:?}", d*1e3, mv*1e3, e.report.as_ref().unwrap().toppled, f.report.as_ref().unwrap().toppled); }
            }
        }
    }
    let q = |v: &mut Vec<f64>, p: f64| { v.sort_by(f64::total_cmp); v[((v.len() - 1) as f64 * p) as usize] * 1e3 };
    println!("dt {dt} it {it}: all n={} median {:.2} p90 {:.2} max {:.1} | moved n={} median {:.2} p90 {:.2} | mean time {:.2} ms", errs.len(), q(&mut errs, 0.5), q(&mut errs, 0.9), q(&mut errs, 1.0), moved_errs.len(), q(&mut moved_errs, 0.5), q(&mut moved_errs, 0.9), total.as_secs_f64()*1e3/count as f64);
}
