//! The table: objects (disks) with colours, and one goal region per colour.

use crate::config::SceneConfig;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// An object's colour; each colour has its own goal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Color {
    /// Goal row 0.
    Red = 0,
    /// Goal row 1.
    Blue = 1,
}

impl Color {
    /// The colour of code 0 (red) or 1 (blue).
    pub fn from_code(code: i64) -> Option<Color> {
        match code {
            0 => Some(Color::Red),
            1 => Some(Color::Blue),
            _ => None,
        }
    }

    /// Index of this colour's goal.
    pub fn index(self) -> usize {
        self as usize
    }
}

/// Why a given scene was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SceneError {
    /// No objects.
    #[error("a scene needs at least one object")]
    Empty,
    /// More objects than observation / action slots.
    #[error("{n} objects but only {slots} slots (scene.max_objects)")]
    TooManyObjects {
        /// Objects given.
        n: usize,
        /// Slots available.
        slots: usize,
    },
    /// Positions and colours disagree in length.
    #[error("{positions} positions but {colors} colours")]
    LengthMismatch {
        /// Positions given.
        positions: usize,
        /// Colours given.
        colors: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("{what} is not finite")]
    NotFinite {
        /// Which value, e.g. `positions[2]`.
        what: String,
    },
    /// Two objects overlap.
    #[error("objects {a} and {b} overlap: centres {dist:.4} m apart, less than 2 r = {min:.4} m")]
    Overlap {
        /// First object.
        a: usize,
        /// Second object.
        b: usize,
        /// Their centre distance (m).
        dist: f64,
        /// The least allowed distance (m).
        min: f64,
    },
    /// An object is off the table.
    #[error("object {0} is off the table")]
    OffTable(usize),
    /// An object overlaps the robot base.
    #[error("object {0} overlaps the robot base")]
    OnRobotBase(usize),
    /// Every object already sits in its goal: there is nothing to do.
    #[error("every object is already sorted")]
    AlreadySorted,
    /// An object is off the table, or no action is valid on this table.
    #[error("no action is valid on this table")]
    Unplayable,
    /// Random sampling found no valid scene.
    #[error("could not sample a valid scene after {0} attempts: the workspace is too small for the objects")]
    SamplingFailed(usize),
}

/// A table: object centres and colours, and the two goal centres (row 0 red, row 1 blue).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    /// Object centres (m).
    pub positions: Vec<[f64; 2]>,
    /// Object colours.
    pub colors: Vec<Color>,
    /// Goal centres, indexed by [`Color::index`].
    pub goals: [[f64; 2]; 2],
}

/// `p` rounded to float32, the precision of observations. Every coordinate the task stores
/// is: sampled and given tables, place points, and push outcomes (rapier computes in f32),
/// so a planner that rebuilds the table from an observation sees it exactly and plans
/// exactly what the env will (a sweep that just reaches its object, say, is valid in both
/// or in neither).
pub fn observable(p: [f64; 2]) -> [f64; 2] {
    [f64::from(p[0] as f32), f64::from(p[1] as f32)]
}

/// Euclidean distance.
pub fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    libm::hypot(a[0] - b[0], a[1] - b[1])
}

const SAMPLE_ATTEMPTS: usize = 1000;

impl Scene {
    /// Object count.
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// True when the table has no objects.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// The goal centre of object `i`.
    pub fn goal_of(&self, i: usize) -> [f64; 2] {
        self.goals[self.colors[i].index()]
    }

    /// Samples a scene as the paper does: `n` objects, half red and half blue (odd n: the
    /// extra one either colour), goals `goal_min_separation` apart, objects `2 r` apart and
    /// none starting inside its own goal.
    pub fn sample(cfg: &SceneConfig, n: usize, rng: &mut ChaCha8Rng) -> Result<Scene, SceneError> {
        let mut colors: Vec<Color> = (0..n)
            .map(|i| if i % 2 == 0 { Color::Red } else { Color::Blue })
            .collect();
        if n % 2 == 1 && rng.random_bool(0.5) {
            colors[n - 1] = Color::Blue;
        }
        let point = |rng: &mut ChaCha8Rng| {
            observable([
                rng.random_range(cfg.workspace_x[0]..=cfg.workspace_x[1]),
                rng.random_range(cfg.workspace_y[0]..=cfg.workspace_y[1]),
            ])
        };
        for _ in 0..SAMPLE_ATTEMPTS {
            let goals = [point(rng), point(rng)];
            if dist(goals[0], goals[1]) < cfg.goal_min_separation {
                continue;
            }
            let mut positions: Vec<[f64; 2]> = Vec::with_capacity(n);
            for &color in &colors {
                let found = (0..SAMPLE_ATTEMPTS).map(|_| point(rng)).find(|&p| {
                    dist(p, goals[color.index()]) > cfg.goal_radius
                        && positions
                            .iter()
                            .all(|&q| dist(p, q) >= 2.0 * cfg.object_radius)
                });
                match found {
                    Some(p) => positions.push(p),
                    None => break,
                }
            }
            if positions.len() == n {
                return Ok(Scene {
                    positions,
                    colors,
                    goals,
                });
            }
        }
        Err(SceneError::SamplingFailed(SAMPLE_ATTEMPTS))
    }

    /// The scene with every coordinate [`observable`].
    pub fn observable(mut self) -> Scene {
        for p in self.positions.iter_mut().chain(self.goals.iter_mut()) {
            *p = observable(*p);
        }
        self
    }

    /// Checks a given scene against the config: counts, finiteness, no overlaps, on the
    /// table, off the robot base. Objects may start sorted.
    pub fn validate(&self, cfg: &SceneConfig, base_radius: f64) -> Result<(), SceneError> {
        let n = self.positions.len();
        if self.colors.len() != n {
            return Err(SceneError::LengthMismatch {
                positions: n,
                colors: self.colors.len(),
            });
        }
        if n == 0 {
            return Err(SceneError::Empty);
        }
        if n > cfg.max_objects {
            return Err(SceneError::TooManyObjects {
                n,
                slots: cfg.max_objects,
            });
        }
        let named = self
            .positions
            .iter()
            .enumerate()
            .map(|(i, p)| (format!("positions[{i}]"), p))
            .chain(
                self.goals
                    .iter()
                    .enumerate()
                    .map(|(i, g)| (format!("goals[{i}]"), g)),
            );
        for (what, p) in named {
            if !(p[0].is_finite() && p[1].is_finite()) {
                return Err(SceneError::NotFinite { what });
            }
        }
        let r = cfg.object_radius;
        for (i, &p) in self.positions.iter().enumerate() {
            if !on_table(cfg, p) {
                return Err(SceneError::OffTable(i));
            }
            if dist(p, [0.0, 0.0]) < base_radius + r {
                return Err(SceneError::OnRobotBase(i));
            }
            for (j, &q) in self.positions.iter().enumerate().skip(i + 1) {
                // A hair of tolerance so scenes of exactly touching disks are accepted, also
                // once rounded to float32 (a few 1e-7 m on a 5 m table).
                let d = dist(p, q);
                if d < 2.0 * r - 1e-6 {
                    return Err(SceneError::Overlap {
                        a: i,
                        b: j,
                        dist: d,
                        min: 2.0 * r,
                    });
                }
            }
        }
        Ok(())
    }
}

/// True when `p` is on the table rectangle.
pub fn on_table(cfg: &SceneConfig, p: [f64; 2]) -> bool {
    (cfg.table_x[0]..=cfg.table_x[1]).contains(&p[0])
        && (cfg.table_y[0]..=cfg.table_y[1]).contains(&p[1])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use rand::SeedableRng;

    #[test]
    fn sampled_scenes_follow_the_rules() {
        let cfg = Config::default().scene;
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for n in 1..=10 {
            for _ in 0..50 {
                let s = Scene::sample(&cfg, n, &mut rng).unwrap();
                s.validate(&cfg, 0.05).unwrap();
                let reds = s.colors.iter().filter(|&&c| c == Color::Red).count();
                assert!(reds == n / 2 || reds == n.div_ceil(2));
                assert!(dist(s.goals[0], s.goals[1]) >= cfg.goal_min_separation);
                for i in 0..n {
                    assert!(dist(s.positions[i], s.goal_of(i)) > cfg.goal_radius);
                    let p = s.positions[i];
                    assert!(p[0] >= cfg.workspace_x[0] && p[0] <= cfg.workspace_x[1]);
                    assert!(p[1] >= cfg.workspace_y[0] && p[1] <= cfg.workspace_y[1]);
                }
            }
        }
    }

    #[test]
    fn same_seed_same_scene() {
        let cfg = Config::default().scene;
        let a = Scene::sample(&cfg, 6, &mut ChaCha8Rng::seed_from_u64(3)).unwrap();
        let b = Scene::sample(&cfg, 6, &mut ChaCha8Rng::seed_from_u64(3)).unwrap();
        let c = Scene::sample(&cfg, 6, &mut ChaCha8Rng::seed_from_u64(4)).unwrap();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn bad_scenes_are_named() {
        let cfg = Config::default().scene;
        let ok = Scene {
            positions: vec![[-0.4, 0.0], [-0.4, 0.1]],
            colors: vec![Color::Red, Color::Blue],
            goals: [[-0.3, 0.2], [-0.5, -0.2]],
        };
        ok.validate(&cfg, 0.05).unwrap();
        let mut overlap = ok.clone();
        overlap.positions[1] = [-0.4, 0.05];
        assert!(matches!(
            overlap.validate(&cfg, 0.05),
            Err(SceneError::Overlap { a: 0, b: 1, .. })
        ));
        let mut nan = ok.clone();
        nan.goals[1][0] = f64::NAN;
        assert_eq!(
            nan.validate(&cfg, 0.05),
            Err(SceneError::NotFinite {
                what: "goals[1]".into()
            })
        );
        let mut off = ok.clone();
        off.positions[0] = [-3.0, 0.0];
        assert_eq!(off.validate(&cfg, 0.05), Err(SceneError::OffTable(0)));
    }
}
