//! The sweep-pose search: which fixed tool orientation and height of a straight sweep puts
//! the most of the arm into the objects' height band.
//!
//! A candidate is a tool height (`timing.push_height`), a roll about the push direction and
//! a tilt below the horizontal (`timing.sweep_roll`, `timing.sweep_tilt`, see
//! [`super::timing::sweep_pose`]). It is scored over a set of representative pushes (a grid
//! of tool starts in the workspace times push directions): a push is feasible when the timing
//! model times it (IK within the joint limits at every sample, the collision check, its
//! branch fallback: every IK branch above the start is tried), and a feasible push's
//! contact is the band-clipped footprint ([`crate::footprint`]) at the sweep's middle sample:
//! its width across the push direction, its depth along it, and which links make it. The
//! IK branches themselves are scored at the sweep start, each alone: their joint limits and
//! collision clearance there.

use super::timing::{sweep_pose, Timing, TimingError};
use super::trajectory::Path;
use super::{Joints, Ur5};
use crate::config::{Config, TimingConfig};
use crate::footprint::Footprint;
use rayon::prelude::*;
use std::sync::Arc;

/// A sweep pose to try.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    /// Tool height (m).
    pub push_height: f64,
    /// Roll about the push direction (rad).
    pub roll: f64,
    /// Tilt below the horizontal (rad).
    pub tilt: f64,
}

/// A push of the representative set: the tool's straight line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SweepLine {
    /// Tool start (m).
    pub start: [f64; 2],
    /// Tool end (m).
    pub end: [f64; 2],
}

/// How one candidate does over the pushes.
#[derive(Debug, Clone, PartialEq)]
pub struct Score {
    /// The candidate.
    pub candidate: Candidate,
    /// Pushes tried.
    pub pushes: usize,
    /// Pushes the timing model accepts.
    pub feasible: usize,
    /// Feasible pushes whose footprint is not empty.
    pub touching: usize,
    /// Median over the feasible pushes of the footprint's width across the push (m; 0 for
    /// an empty footprint).
    pub median_width: f64,
    /// Median over the feasible pushes of the footprint's depth along the push (m).
    pub median_depth: f64,
    /// Median over the feasible pushes of the lowest point of the forearm's collision shape
    /// above the table (m).
    pub forearm_clearance: f64,
    /// Each link with a slice in the footprint, and in how many feasible pushes.
    pub links: Vec<(Arc<str>, usize)>,
    /// For the feasible pushes in which the forearm has a slice: the angle between the
    /// push direction and the radial direction from the base to the tool (degrees, 0 to
    /// 180).
    pub forearm_angles: Vec<f64>,
    /// The same angle for every feasible push.
    pub angles: Vec<f64>,
}

/// One IK branch at the sweep start, alone.
#[derive(Debug, Clone, PartialEq)]
pub struct BranchScore {
    /// The solution's index in [`Ur5::ik`]'s order (shoulder, wrist, elbow branches; a
    /// start where some branch is out of the joint limits shifts the later ones down).
    pub branch: usize,
    /// Starts at which the branch exists within the joint limits.
    pub reachable: usize,
    /// Of those, the starts at which it clears the table and the base by the margin.
    pub free: usize,
    /// Median height of the elbow (`forearm_link`'s origin) where reachable (m).
    pub elbow_height: f64,
    /// Median footprint width where free (m).
    pub median_width: f64,
}

/// The representative pushes: tool starts on a 4 x 5 grid over the workspace, each pushed
/// 0.15 m in 8 directions.
pub fn representative_pushes(config: &Config) -> Vec<SweepLine> {
    let [x0, x1] = config.scene.workspace_x;
    let [y0, y1] = config.scene.workspace_y;
    let mut out = Vec::new();
    for i in 0..4 {
        for j in 0..5 {
            let start = [
                x0 + (x1 - x0) * i as f64 / 3.0,
                y0 + (y1 - y0) * j as f64 / 4.0,
            ];
            for k in 0..8 {
                let (sin, cos) = libm::sincos(std::f64::consts::TAU * k as f64 / 8.0);
                out.push(SweepLine {
                    start,
                    end: [start[0] + 0.15 * cos, start[1] + 0.15 * sin],
                });
            }
        }
    }
    out
}

fn with_candidate(cfg: &TimingConfig, c: Candidate) -> TimingConfig {
    TimingConfig {
        push_height: c.push_height,
        sweep_roll: c.roll,
        sweep_tilt: c.tilt,
        ..cfg.clone()
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The angle between the push direction of `line` and the radial direction from the base to
/// its start (degrees, 0 to 180).
fn radial_angle(line: &SweepLine) -> f64 {
    let d = [line.end[0] - line.start[0], line.end[1] - line.start[1]];
    let r = line.start;
    let cross = r[0] * d[1] - r[1] * d[0];
    let dot = r[0] * d[0] + r[1] * d[1];
    libm::atan2(cross.abs(), dot).to_degrees()
}

/// Scores `candidate` over `pushes` with the timing settings `cfg` and the band
/// `[0, band]`.
pub fn evaluate(
    robot: &Ur5,
    cfg: &TimingConfig,
    band: f64,
    candidate: Candidate,
    pushes: &[SweepLine],
) -> Result<Score, TimingError> {
    let timing = Timing::new(robot.clone(), with_candidate(cfg, candidate))?;
    let shapes = robot.collision().shapes();
    let forearm = shapes.iter().position(|s| &*s.link == "forearm_link");
    let mut counts = vec![0usize; shapes.len()];
    let (mut widths, mut depths, mut clearances) = (Vec::new(), Vec::new(), Vec::new());
    let (mut angles, mut forearm_angles) = (Vec::new(), Vec::new());
    let mut touching = 0;
    for line in pushes {
        let Ok(t) = timing.push(line.start, line.end) else {
            continue;
        };
        let Some(Path::Cartesian { samples, .. }) = t.sweep().map(|s| &s.path) else {
            continue;
        };
        let q: Joints = samples[samples.len() / 2];
        let fp = Footprint::of(robot, &q, band);
        let d = {
            let (dx, dy) = (line.end[0] - line.start[0], line.end[1] - line.start[1]);
            let l = libm::hypot(dx, dy);
            [dx / l, dy / l]
        };
        let tool = robot.fk(&q).translation.vector;
        let (w, dep) = match fp.bounds([tool.x, tool.y], d) {
            Some([u0, u1, v0, v1]) => (v1 - v0, u1 - u0),
            None => (0.0, 0.0),
        };
        widths.push(w);
        depths.push(dep);
        angles.push(radial_angle(line));
        if !fp.is_empty() {
            touching += 1;
        }
        for s in &fp.slices {
            counts[s.shape] += 1;
            if Some(s.shape) == forearm {
                forearm_angles.push(radial_angle(line));
            }
        }
        if let Some(f) = forearm {
            let pose = robot.shape_poses(&q)[f];
            clearances.push(shapes[f].geometry.lowest_z(&pose));
        }
    }
    let mut links: Vec<(Arc<str>, usize)> = Vec::new();
    for (shape, n) in shapes.iter().zip(&counts) {
        match links.iter_mut().find(|(l, _)| *l == shape.link) {
            Some((_, m)) => *m = (*m).max(*n),
            None => links.push((shape.link.clone(), *n)),
        }
    }
    links.retain(|(_, n)| *n > 0);
    Ok(Score {
        candidate,
        pushes: pushes.len(),
        feasible: widths.len(),
        touching,
        median_width: median(widths),
        median_depth: median(depths),
        forearm_clearance: median(clearances),
        links,
        forearm_angles,
        angles,
    })
}

/// Scores every candidate (in parallel; the order of `candidates` is kept).
pub fn search(
    robot: &Ur5,
    cfg: &TimingConfig,
    band: f64,
    candidates: &[Candidate],
    pushes: &[SweepLine],
) -> Result<Vec<Score>, TimingError> {
    crate::pool::install(|| {
        candidates
            .par_iter()
            .map(|&c| evaluate(robot, cfg, band, c, pushes))
            .collect()
    })
}

/// Scores each IK branch of `candidate` at the sweep starts of `pushes`, each branch alone.
pub fn branches(
    robot: &Ur5,
    cfg: &TimingConfig,
    band: f64,
    candidate: Candidate,
    pushes: &[SweepLine],
) -> Vec<BranchScore> {
    let elbow = robot
        .collision()
        .shapes()
        .iter()
        .position(|s| &*s.link == "forearm_link");
    let mut per: Vec<(usize, usize, Vec<f64>, Vec<f64>)> =
        vec![(0, 0, Vec::new(), Vec::new()); super::ik::MAX_SOLUTIONS];
    for line in pushes {
        let d = {
            let (dx, dy) = (line.end[0] - line.start[0], line.end[1] - line.start[1]);
            let l = libm::hypot(dx, dy);
            [dx / l, dy / l]
        };
        let pose = sweep_pose(
            line.start[0],
            line.start[1],
            candidate.push_height,
            d,
            candidate.roll,
            candidate.tilt,
        );
        for (b, q) in robot.ik(&pose).into_iter().enumerate() {
            let entry = &mut per[b];
            entry.0 += 1;
            if let Some(e) = elbow {
                entry.2.push(robot.shape_poses(&q)[e].translation.vector.z);
            }
            if robot.first_contact(&q, cfg.collision_margin).is_none() {
                entry.1 += 1;
                let fp = Footprint::of(robot, &q, band);
                let tool = robot.fk(&q).translation.vector;
                let w = fp
                    .bounds([tool.x, tool.y], d)
                    .map_or(0.0, |[_, _, v0, v1]| v1 - v0);
                entry.3.push(w);
            }
        }
    }
    per.into_iter()
        .enumerate()
        .map(|(branch, (reachable, free, elbows, widths))| BranchScore {
            branch,
            reachable,
            free,
            elbow_height: median(elbows),
            median_width: median(widths),
        })
        .collect()
}
