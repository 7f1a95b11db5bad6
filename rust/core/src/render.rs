//! A top-down picture of the sorting table, drawn with tiny-skia into RGB bytes.
//!
//! # View
//!
//! The image looks down on the table from above, as seen from behind the robot: image up
//! is world `-x` (the direction the arm reaches, so the workspace is drawn above the
//! robot) and image right is world `+y`. This is a rotation, not a mirror image.
//!
//! The visible region is derived from the config: the bounding box of the workspace
//! rectangle grown by the goal radius (so a goal circle is always whole) and of the robot
//! base disk, grown on every side by [`VIEW_MARGIN`] for the pusher and the arm, then
//! widened along one axis to the image's aspect ratio and centred. The default config
//! gives, in a square image, `x` in about `[-0.875, 0.225]` and `y` in `[-0.55, 0.55]`.
//! The table rectangle (`scene.table_x`, `scene.table_y`) is drawn light, anything
//! beyond it darker, so the edge an object falls off is visible where it is in view.
//!
//! # Layers
//!
//! Back to front: floor and table, goal circles (translucent), robot base, arm, overlay,
//! objects. The objects are on top on purpose (the arm and the pusher are really above
//! them): the picture is a schematic in which no object is ever hidden, so the pixel at an
//! object's centre is always that object's colour.

use crate::config::{Config, PushConfig, PushModel};
use crate::footprint::Footprint;
use crate::push::pusher_corners;
use crate::robot::timing::Timing;
use crate::robot::trajectory::{self, Segment};
use crate::robot::Ur5;
use crate::scene::{dist, Color, Scene};
use nalgebra::Isometry3;
use tiny_skia::{
    FillRule, LineCap, LineJoin, Paint, Path, PathBuilder, Pixmap, Rect, Stroke, StrokeDash,
    Transform,
};

/// Largest width or height of a frame (pixels).
pub const MAX_SIZE: u32 = 4096;

/// Room around the goals and the base in the default view (m): enough for the pusher
/// footprint at a goal's rim and for the arm's links near the base.
pub const VIEW_MARGIN: f64 = 0.10;

/// Why a renderer could not be built.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RenderError {
    /// A side is zero or larger than [`MAX_SIZE`].
    #[error("frame size {width}x{height} is invalid: each side must be in 1..={MAX_SIZE}")]
    BadSize {
        /// The width asked for.
        width: u32,
        /// The height asked for.
        height: u32,
    },
    /// Under `push.model = "arm"`, the config's robot could not be loaded.
    #[error("cannot load the robot whose footprint the frames draw: {0}")]
    Robot(String),
    /// Under `push.model = "arm"`, the config's timing model could not be built.
    #[error("cannot build the timing model whose pushes the frames draw: {0}")]
    Timing(String),
}

/// What the last action did, drawn over the table.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Overlay {
    /// Nothing.
    None,
    /// A pick and place: a dashed line from the pick point to the place point, and a ring
    /// at the place point.
    Pick {
        /// Where the object was picked (m).
        from: [f64; 2],
        /// Where it is placed (m).
        to: [f64; 2],
    },
    /// A forearm sweep: the line swept by the pusher centre and the pusher footprint at
    /// both ends (dashed at the end), plus the pusher itself while animating. The pusher
    /// is the config's: the paper's block (`push.model = "paper"`), or the arm's
    /// band-clipped footprint ([`Footprint::of`], drawn as its slices) with the arm where
    /// the push's timing ([`Timing::push`] from `start` to `end`, as planned and executed)
    /// has it when the tool is at the point (`push.model = "arm"`: the points are then the
    /// tool's, and `dir` only says whether footprints are drawn).
    Push {
        /// Pusher centre (arm: tool position) at the start of the sweep (m).
        start: [f64; 2],
        /// Pusher centre (arm: tool position) at the end of the sweep (m).
        end: [f64; 2],
        /// Push direction; normalised here, a zero vector draws no footprints.
        dir: [f64; 2],
        /// The pusher's current centre (arm: tool position) while animating (m), drawn
        /// filled.
        pusher: Option<[f64; 2]>,
    },
}

/// An RGBA colour, straight (not premultiplied) alpha.
#[derive(Clone, Copy)]
struct Rgba(u8, u8, u8, u8);

const FLOOR: Rgba = Rgba(96, 100, 108, 255);
const TABLE: Rgba = Rgba(236, 232, 222, 255);
const RED: Rgba = Rgba(220, 40, 40, 255);
const BLUE: Rgba = Rgba(40, 80, 220, 255);
const OBJECT_EDGE: Rgba = Rgba(30, 30, 30, 255);
// Goal fills are light tints so an object on a goal still reads as the object's colour.
const RED_GOAL_FILL: Rgba = Rgba(230, 60, 60, 80);
const BLUE_GOAL_FILL: Rgba = Rgba(60, 100, 230, 80);
const RED_GOAL_EDGE: Rgba = Rgba(200, 40, 40, 255);
const BLUE_GOAL_EDGE: Rgba = Rgba(40, 70, 200, 255);
const BASE: Rgba = Rgba(160, 160, 160, 255);
const BASE_EDGE: Rgba = Rgba(80, 80, 80, 255);
const ARM: Rgba = Rgba(50, 50, 55, 255);
const JOINT: Rgba = Rgba(25, 25, 25, 255);
// Orange and green: far from both object colours and from the greys.
const PUSHER: Rgba = Rgba(240, 150, 20, 255);
const PUSHER_FILL: Rgba = Rgba(240, 150, 20, 115);
const PICK: Rgba = Rgba(20, 150, 90, 255);

// Line widths and sizes in metres, so a frame looks the same at every resolution; each
// is kept at least `MIN_LINE_PX` wide so thin lines survive small frames.
const GOAL_EDGE_M: f64 = 0.004;
const OBJECT_EDGE_M: f64 = 0.003;
const ARM_M: f64 = 0.025;
const JOINT_RADIUS_M: f64 = 0.018;
const OVERLAY_M: f64 = 0.005;
const DASH_M: f64 = 0.02;
const PLACE_RING_SCALE: f64 = 1.5;
const MIN_LINE_PX: f64 = 0.75;
/// Consecutive arm points closer than this on screen (pixels) are one joint.
const SAME_POINT_PX: f64 = 0.5;

/// Draws top-down frames of the table into a reused pixmap.
#[derive(Debug, Clone)]
pub struct Renderer {
    pixmap: Pixmap,
    width: u32,
    height: u32,
    /// Pixels per metre.
    scale: f64,
    /// World point drawn at the image centre.
    centre: [f64; 2],
    table_x: [f64; 2],
    table_y: [f64; 2],
    object_radius: f64,
    goal_radius: f64,
    base_radius: f64,
    push: PushConfig,
    /// Under `push.model = "arm"`: what places the arm whose footprint is drawn.
    arm: Option<ArmView>,
}

/// The arm whose footprint the frames draw (`push.model = "arm"`).
#[derive(Debug, Clone)]
struct ArmView {
    /// The config's timing model, which times every planned push.
    timing: Timing,
    /// The object-height band the footprint is cut by (m).
    band: f64,
    /// The sweep last drawn: its ends and its timed Cartesian segment (`None` when
    /// infeasible), kept because the frames of one push ask for it again and again.
    last: Option<([f64; 2], [f64; 2], Option<Segment>)>,
}

impl ArmView {
    /// The footprint with the tool at `c` on the sweep from `start` to `end`, the arm
    /// where the push's timing ([`Timing::push`], as planned and executed, IK branch
    /// included) has it then; `None` for an infeasible sweep or a non-finite `c`.
    fn footprint(&mut self, start: [f64; 2], end: [f64; 2], c: [f64; 2]) -> Option<Footprint> {
        if !matches!(&self.last, Some((s, e, _)) if *s == start && *e == end) {
            let sweep = self.timing.push(start, end).ok();
            self.last = Some((start, end, sweep.and_then(|t| t.sweep().cloned())));
        }
        let seg = self.last.as_ref()?.2.as_ref()?;
        let trajectory::Path::Cartesian { times, .. } = &seg.path else {
            return None;
        };
        let d = [end[0] - start[0], end[1] - start[1]];
        let along =
            ((c[0] - start[0]) * d[0] + (c[1] - start[1]) * d[1]) / (d[0] * d[0] + d[1] * d[1]);
        if !along.is_finite() || times.len() < 2 {
            return None;
        }
        // The samples are evenly spaced along the line: the time the tool passes `c`.
        let x = along.clamp(0.0, 1.0) * (times.len() - 1) as f64;
        let k = (x.floor() as usize).min(times.len() - 2);
        let t = times[k] + (times[k + 1] - times[k]) * (x - k as f64);
        Some(Footprint::of(
            self.timing.robot(),
            &seg.config_at(t),
            self.band,
        ))
    }
}

impl Renderer {
    /// A renderer of `width` x `height` frames for the table of `config` (see the module
    /// docs for the view) and its pusher ([`Overlay::Push`]). Fails when a side is zero or
    /// above [`MAX_SIZE`], or, under `push.model = "arm"`, when the config's robot or
    /// timing model cannot be built.
    pub fn new(width: u32, height: u32, config: &Config) -> Result<Renderer, RenderError> {
        let bad = RenderError::BadSize { width, height };
        if width == 0 || height == 0 || width > MAX_SIZE || height > MAX_SIZE {
            return Err(bad);
        }
        let pixmap = Pixmap::new(width, height).ok_or(bad)?;
        let arm = match config.push.model {
            PushModel::Paper => None,
            PushModel::Arm => {
                let robot = Ur5::from_config(&config.robot)
                    .map_err(|e| RenderError::Robot(e.to_string()))?;
                let timing = Timing::new(robot, config.timing.clone())
                    .map_err(|e| RenderError::Timing(e.to_string()))?;
                Some(ArmView {
                    timing,
                    band: config.scene.object_height,
                    last: None,
                })
            }
        };
        let s = &config.scene;
        let base = config.robot.base_radius;
        let grow = s.goal_radius + VIEW_MARGIN;
        let x = [
            (s.workspace_x[0] - grow).min(-base - VIEW_MARGIN),
            (s.workspace_x[1] + grow).max(base + VIEW_MARGIN),
        ];
        let y = [
            (s.workspace_y[0] - grow).min(-base - VIEW_MARGIN),
            (s.workspace_y[1] + grow).max(base + VIEW_MARGIN),
        ];
        // World x runs down the rows and world y along the columns.
        let scale = (f64::from(height) / (x[1] - x[0])).min(f64::from(width) / (y[1] - y[0]));
        Ok(Renderer {
            pixmap,
            width,
            height,
            scale,
            centre: [(x[0] + x[1]) / 2.0, (y[0] + y[1]) / 2.0],
            table_x: s.table_x,
            table_y: s.table_y,
            object_radius: s.object_radius,
            goal_radius: s.goal_radius,
            base_radius: base,
            push: config.push.clone(),
            arm,
        })
    }

    /// Frame width (pixels).
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Frame height (pixels).
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Pixel (column, row) of a world point (x, y), in continuous pixel coordinates: the
    /// pixel at column `c`, row `r` covers `[c, c + 1) x [r, r + 1)`, so the pixel showing
    /// `p` is `(floor(column), floor(row))`. Tests and the Python side use it to check
    /// colours at projected centres.
    pub fn to_pixel(&self, p: [f64; 2]) -> (f64, f64) {
        (
            f64::from(self.width) / 2.0 + self.scale * (p[1] - self.centre[1]),
            f64::from(self.height) / 2.0 + self.scale * (p[0] - self.centre[0]),
        )
    }

    /// Draw one frame into the internal pixmap and write RGB (no alpha) bytes, row-major,
    /// `height * width * 3`, into `out` (resized, no reallocation when the size is
    /// unchanged).
    ///
    /// `arm` is the arm's link poses in chain order (as [`crate::robot::Ur5::link_poses`]
    /// gives them); their origins, projected onto the table, are drawn as a chain. Empty
    /// draws no arm. Non-finite points are left out.
    pub fn render_rgb(
        &mut self,
        scene: &Scene,
        arm: &[(String, Isometry3<f64>)],
        overlay: &Overlay,
        out: &mut Vec<u8>,
    ) {
        self.draw(scene, arm, overlay);
        out.resize(self.width as usize * self.height as usize * 3, 0);
        // Every frame starts from an opaque fill, so the premultiplied pixels are the
        // straight colours and alpha can simply be dropped.
        for (rgb, rgba) in out
            .chunks_exact_mut(3)
            .zip(self.pixmap.data().chunks_exact(4))
        {
            rgb.copy_from_slice(&rgba[..3]);
        }
    }

    fn draw(&mut self, scene: &Scene, arm: &[(String, Isometry3<f64>)], overlay: &Overlay) {
        self.pixmap.fill(color(FLOOR));
        self.draw_table();
        for (colour, fill, edge) in [
            (Color::Red, RED_GOAL_FILL, RED_GOAL_EDGE),
            (Color::Blue, BLUE_GOAL_FILL, BLUE_GOAL_EDGE),
        ] {
            let goal = scene.goals[colour.index()];
            if let Some(path) = self.circles(std::iter::once(goal), self.goal_radius) {
                self.fill(&path, fill);
                self.stroke(&path, edge, self.line(GOAL_EDGE_M), false);
            }
        }
        self.outlined_disks(
            std::iter::once([0.0, 0.0]),
            self.base_radius,
            BASE,
            BASE_EDGE,
        );
        self.draw_arm(arm);
        self.draw_overlay(overlay);
        for (colour, fill) in [(Color::Red, RED), (Color::Blue, BLUE)] {
            let centres = scene
                .positions
                .iter()
                .zip(&scene.colors)
                .filter(|&(_, &c)| c == colour)
                .map(|(&p, _)| p);
            self.outlined_disks(centres, self.object_radius, fill, OBJECT_EDGE);
        }
    }

    /// Opaque disks of `radius` (m) with a thin outline, as a dark disk under a smaller
    /// coloured one: two fills cost less than a fill and a stroke, and batching all the
    /// disks into one path per layer saves per-call overhead. A radius of zero draws
    /// nothing (a base of radius 0 is no base).
    fn outlined_disks(
        &mut self,
        centres: impl Iterator<Item = [f64; 2]> + Clone,
        radius: f64,
        fill: Rgba,
        edge: Rgba,
    ) {
        if radius <= 0.0 {
            return;
        }
        let half_edge = f64::from(self.line(OBJECT_EDGE_M)) / self.scale / 2.0;
        if let Some(path) = self.circles(centres.clone(), radius + half_edge) {
            self.fill(&path, edge);
        }
        if let Some(path) = self.circles(centres, radius - half_edge) {
            self.fill(&path, fill);
        }
    }

    fn draw_table(&mut self) {
        let (l, t) = self.to_pixel([self.table_x[0], self.table_y[0]]);
        let (r, b) = self.to_pixel([self.table_x[1], self.table_y[1]]);
        // Clamped to just past the frame so a huge table stays a small, valid rectangle.
        let (w, h) = (f64::from(self.width) + 1.0, f64::from(self.height) + 1.0);
        let rect = Rect::from_ltrb(
            l.clamp(-1.0, w) as f32,
            t.clamp(-1.0, h) as f32,
            r.clamp(-1.0, w) as f32,
            b.clamp(-1.0, h) as f32,
        );
        if let Some(rect) = rect {
            let mut paint = Paint::default();
            paint.set_color(color(TABLE));
            self.pixmap
                .fill_rect(rect, &paint, Transform::identity(), None);
        }
    }

    fn draw_overlay(&mut self, overlay: &Overlay) {
        let width = self.line(OVERLAY_M);
        match *overlay {
            Overlay::None => {}
            Overlay::Pick { from, to } => {
                if let Some(path) = self.polygon(&[from, to], false) {
                    self.stroke(&path, PICK, width, true);
                }
                let ring = self.object_radius * PLACE_RING_SCALE;
                if let Some(path) = self.circles(std::iter::once(to), ring) {
                    self.stroke(&path, PICK, width, false);
                }
            }
            Overlay::Push {
                start,
                end,
                dir,
                pusher,
            } => {
                if let Some(path) = self.polygon(&[start, end], false) {
                    self.stroke(&path, PUSHER, width, false);
                }
                let n = libm::hypot(dir[0], dir[1]);
                if !(n.is_finite() && n > 0.0) {
                    return;
                }
                let dir = [dir[0] / n, dir[1] / n];
                let (at_start, at_end, moving) = match self.arm.as_mut() {
                    None => {
                        let block = |c| self.polygon(&pusher_corners(c, dir, &self.push), true);
                        (block(start), block(end), pusher.and_then(block))
                    }
                    Some(arm) => {
                        let mut at = |c| arm.footprint(start, end, c);
                        let footprints = (at(start), at(end), pusher.and_then(at));
                        let slices = |f: Option<Footprint>| self.slices(&f?);
                        (
                            slices(footprints.0),
                            slices(footprints.1),
                            slices(footprints.2),
                        )
                    }
                };
                if let Some(path) = at_start {
                    self.stroke(&path, PUSHER, width, false);
                }
                if let Some(path) = at_end {
                    self.stroke(&path, PUSHER, width, true);
                }
                if let Some(path) = moving {
                    self.fill(&path, PUSHER_FILL);
                    self.stroke(&path, PUSHER, width, false);
                }
            }
        }
    }

    fn draw_arm(&mut self, arm: &[(String, Isometry3<f64>)]) {
        let same = SAME_POINT_PX / self.scale;
        let mut points: Vec<[f64; 2]> = Vec::with_capacity(arm.len());
        for (_, pose) in arm {
            let v = pose.translation.vector;
            let p = [v[0], v[1]];
            let duplicate = points.last().is_some_and(|&q| dist(p, q) < same);
            if p[0].is_finite() && p[1].is_finite() && !duplicate {
                points.push(p);
            }
        }
        // A single point is no path: `finish` declines it.
        if let Some(path) = self.polygon(&points, false) {
            self.stroke(&path, ARM, self.line(ARM_M), false);
        }
        let joint = JOINT_RADIUS_M.max(MIN_LINE_PX / self.scale);
        if let Some(path) = self.circles(points.into_iter(), joint) {
            self.fill(&path, JOINT);
        }
    }

    /// The slices of `footprint` as one path (all counter-clockwise, so where slices
    /// overlap they fill once); `None` for an empty footprint or a non-finite point.
    fn slices(&self, footprint: &Footprint) -> Option<Path> {
        let mut pb = PathBuilder::new();
        for slice in &footprint.slices {
            self.trace(&mut pb, &slice.hull, true);
        }
        pb.finish()
    }

    /// Circles of one radius (m) around the finite ones of `centres`, as one path; `None`
    /// when there are none or the radius is not positive.
    fn circles(&self, centres: impl Iterator<Item = [f64; 2]>, radius: f64) -> Option<Path> {
        let r = (radius * self.scale) as f32;
        let mut pb = PathBuilder::new();
        for p in centres {
            let (c, row) = self.to_pixel(p);
            if c.is_finite() && row.is_finite() {
                pb.push_circle(c as f32, row as f32, r);
            }
        }
        pb.finish()
    }

    /// The polyline through `points` (m), closed or open; `None` if a point is not
    /// finite (the bounds are then not finite, which `finish` rejects).
    fn polygon(&self, points: &[[f64; 2]], closed: bool) -> Option<Path> {
        let mut pb = PathBuilder::with_capacity(points.len() + 1, points.len());
        self.trace(&mut pb, points, closed);
        pb.finish()
    }

    /// Adds the polyline through `points` (m), closed or open, to `pb` as a new contour.
    fn trace(&self, pb: &mut PathBuilder, points: &[[f64; 2]], closed: bool) {
        for (i, &p) in points.iter().enumerate() {
            let (c, r) = self.to_pixel(p);
            if i == 0 {
                pb.move_to(c as f32, r as f32);
            } else {
                pb.line_to(c as f32, r as f32);
            }
        }
        if closed {
            pb.close();
        }
    }

    /// A line width of `metres`, in pixels, at least [`MIN_LINE_PX`].
    fn line(&self, metres: f64) -> f32 {
        (metres * self.scale).max(MIN_LINE_PX) as f32
    }

    fn fill(&mut self, path: &Path, colour: Rgba) {
        let mut paint = Paint::default();
        paint.set_color(color(colour));
        self.pixmap
            .fill_path(path, &paint, FillRule::Winding, Transform::identity(), None);
    }

    fn stroke(&mut self, path: &Path, colour: Rgba, width: f32, dashed: bool) {
        let mut paint = Paint::default();
        paint.set_color(color(colour));
        let dash_px = (DASH_M * self.scale).max(2.0) as f32;
        let stroke = Stroke {
            width,
            line_cap: LineCap::Round,
            line_join: LineJoin::Round,
            // Dashes as long as the gaps; `new` only fails on invalid arrays.
            dash: if dashed {
                StrokeDash::new(vec![dash_px, dash_px], 0.0)
            } else {
                None
            },
            ..Stroke::default()
        };
        self.pixmap
            .stroke_path(path, &paint, &stroke, Transform::identity(), None);
    }
}

fn color(c: Rgba) -> tiny_skia::Color {
    tiny_skia::Color::from_rgba8(c.0, c.1, c.2, c.3)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Translation3;

    const W: u32 = 256;
    const H: u32 = 256;

    fn scene() -> Scene {
        Scene {
            positions: vec![[-0.40, -0.05], [-0.30, 0.05], [-0.50, 0.20], [-0.35, -0.25]],
            colors: vec![Color::Red, Color::Blue, Color::Red, Color::Blue],
            goals: [[-0.45, 0.20], [-0.45, -0.15]],
        }
    }

    fn pixel(r: &Renderer, frame: &[u8], p: [f64; 2]) -> [u8; 3] {
        let (c, row) = r.to_pixel(p);
        let (c, row) = (c.floor() as usize, row.floor() as usize);
        assert!(
            c < r.width() as usize && row < r.height() as usize,
            "{p:?} off frame"
        );
        let i = (row * r.width() as usize + c) * 3;
        [frame[i], frame[i + 1], frame[i + 2]]
    }

    fn render(
        r: &mut Renderer,
        scene: &Scene,
        arm: &[(String, Isometry3<f64>)],
        o: &Overlay,
    ) -> Vec<u8> {
        let mut out = Vec::new();
        r.render_rgb(scene, arm, o, &mut out);
        out
    }

    fn arm() -> Vec<(String, Isometry3<f64>)> {
        [
            [0.0, 0.0, 0.0],
            [0.0, 0.0, 0.09],
            [0.05, -0.12, 0.4],
            [-0.3, -0.1, 0.3],
            [-0.35, -0.1, 0.2],
        ]
        .iter()
        .enumerate()
        .map(|(i, &[x, y, z])| (format!("link{i}"), Translation3::new(x, y, z).into()))
        .collect()
    }

    fn is_red([r, g, b]: [u8; 3]) -> bool {
        r > 150 && g < 100 && b < 100
    }

    fn is_blue([r, g, b]: [u8; 3]) -> bool {
        b > 150 && r < 100 && g < 130
    }

    #[test]
    fn objects_goals_and_base_have_their_colours() {
        let config = Config::default();
        let s = scene();
        for (w, h) in [(W, H), (84, 84), (320, 200)] {
            let mut r = Renderer::new(w, h, &config).unwrap();
            let frame = render(&mut r, &s, &arm(), &Overlay::None);
            assert_eq!(frame.len(), (w * h * 3) as usize);
            for (&p, &c) in s.positions.iter().zip(&s.colors) {
                let px = pixel(&r, &frame, p);
                match c {
                    Color::Red => assert!(is_red(px), "{w}x{h}: red object at {p:?} is {px:?}"),
                    Color::Blue => assert!(is_blue(px), "{w}x{h}: blue object at {p:?} is {px:?}"),
                }
            }
            let table = pixel(&r, &frame, [-0.8, -0.5]);
            let [rg, gg, bg] = pixel(&r, &frame, s.goals[0]);
            assert!(
                rg > 200
                    && i32::from(rg) - i32::from(gg) > 30
                    && i32::from(rg) - i32::from(bg) > 30
            );
            assert!(table != [rg, gg, bg]);
            let [rb, gb, bb] = pixel(&r, &frame, s.goals[1]);
            assert!(
                i32::from(bb) - i32::from(rb) > 30 && bb > 200,
                "{w}x{h}: blue goal {:?}",
                [rb, gb, bb]
            );
        }
    }

    #[test]
    fn base_is_grey_and_differs_from_floor_and_table() {
        let config = Config::default();
        let mut r = Renderer::new(W, H, &config).unwrap();
        let frame = render(&mut r, &scene(), &[], &Overlay::None);
        let [red, green, blue] = pixel(&r, &frame, [0.0, 0.0]);
        assert!(
            red.abs_diff(green) < 10 && green.abs_diff(blue) < 10,
            "{red} {green} {blue}"
        );
        assert!((100..200).contains(&red));
        assert_ne!([red, green, blue], pixel(&r, &frame, [-0.8, -0.5]));
        assert_ne!([red, green, blue], pixel(&r, &frame, [0.15, 0.3]));
    }

    #[test]
    fn a_base_of_radius_zero_is_not_drawn() {
        let config = Config::from_toml_str("[robot]\nbase_radius = 0.0").unwrap();
        let mut r = Renderer::new(W, H, &config).unwrap();
        let frame = render(&mut r, &scene(), &[], &Overlay::None);
        // Pixels at and near the origin look like those in the same rows away from it.
        for x in [0.0, -0.01, 0.01] {
            assert_eq!(pixel(&r, &frame, [x, 0.0]), pixel(&r, &frame, [x, 0.2]));
        }
    }

    #[test]
    fn view_is_a_rotation_with_the_workspace_above_the_robot() {
        let r = Renderer::new(W, H, &Config::default()).unwrap();
        let (c0, r0) = r.to_pixel([0.0, 0.0]);
        let (c1, r1) = r.to_pixel([-0.5, 0.0]);
        let (c2, r2) = r.to_pixel([0.0, 0.5]);
        assert!(r1 < r0 && (c1 - c0).abs() < 1e-9, "-x is up");
        assert!(c2 > c0 && (r2 - r0).abs() < 1e-9, "+y is right");
        // The whole workspace with its goal circles, and the base, are in view, wherever
        // the config puts them.
        let shifted = Config::from_toml_str(
            "[scene]\nworkspace_x = [-0.9, -0.6]\nworkspace_y = [0.3, 0.7]\ngoal_radius = 0.1",
        )
        .unwrap();
        for (config, (w, h)) in [(Config::default(), (W, H)), (shifted, (120, 300))] {
            let r = Renderer::new(w, h, &config).unwrap();
            let s = &config.scene;
            let xs = [
                s.workspace_x[0] - s.goal_radius,
                s.workspace_x[1] + s.goal_radius,
                0.0,
            ];
            let ys = [
                s.workspace_y[0] - s.goal_radius,
                s.workspace_y[1] + s.goal_radius,
                0.0,
            ];
            for x in xs {
                for y in ys {
                    let (c, row) = r.to_pixel([x, y]);
                    let inside =
                        (0.0..f64::from(w)).contains(&c) && (0.0..f64::from(h)).contains(&row);
                    assert!(inside, "{w}x{h}: ({x}, {y}) at ({c}, {row})");
                }
            }
        }
    }

    #[test]
    fn arm_is_drawn_under_the_objects() {
        let config = Config::default();
        let mut r = Renderer::new(W, H, &config).unwrap();
        let s = scene();
        let bare = render(&mut r, &s, &[], &Overlay::None);
        let with_arm = render(&mut r, &s, &arm(), &Overlay::None);
        // Midway along the segment to the fourth link: dark grey.
        let [red, green, blue] = pixel(&r, &with_arm, [-0.125, -0.11]);
        assert!(red < 80 && green < 80 && blue < 80, "{red} {green} {blue}");
        assert_ne!(bare, with_arm);
    }

    #[test]
    fn push_overlay_marks_the_sweep() {
        let config = Config::default();
        let mut r = Renderer::new(W, H, &config).unwrap();
        let s = scene();
        let plain = render(&mut r, &s, &[], &Overlay::None);
        let overlay = Overlay::Push {
            start: [-0.70, -0.40],
            end: [-0.70, 0.0],
            dir: [0.0, 2.0],
            pusher: Some([-0.70, -0.2]),
        };
        let pushed = render(&mut r, &s, &[], &overlay);
        for y in [-0.35, -0.3, -0.1, -0.05] {
            let p = [-0.70, y];
            assert_ne!(
                pixel(&r, &plain, p),
                pixel(&r, &pushed, p),
                "sweep at {p:?}"
            );
        }
        // The start footprint's back edge is outlined.
        let edge = [-0.60, -0.44];
        assert_ne!(pixel(&r, &plain, edge), pixel(&r, &pushed, edge));
        // Inside the animated pusher, off the sweep line: orange tint over the table.
        let [red, green, blue] = pixel(&r, &pushed, [-0.65, -0.17]);
        assert!(
            red > 200 && blue < 180 && green > blue,
            "{red} {green} {blue}"
        );
        // Objects stay on top even under the pusher and its footprints.
        let over_object = Overlay::Push {
            start: s.positions[1],
            end: s.positions[0],
            dir: [1.0, 1.0],
            pusher: Some(s.positions[1]),
        };
        let covered = render(&mut r, &s, &[], &over_object);
        assert!(is_blue(pixel(&r, &covered, s.positions[1])));
        assert!(is_red(pixel(&r, &covered, s.positions[0])));
        // A zero direction still draws the line but no footprints.
        let degenerate = Overlay::Push {
            start: [-0.70, -0.40],
            end: [-0.70, 0.0],
            dir: [0.0, 0.0],
            pusher: None,
        };
        let line_only = render(&mut r, &s, &[], &degenerate);
        assert_ne!(line_only, plain);
        assert_eq!(pixel(&r, &line_only, edge), pixel(&r, &plain, edge));
    }

    /// Sort-v1's config: the arm's footprint is the pusher.
    fn v1() -> Config {
        Config::from_toml_str(include_str!("../../../configs/v1.toml")).unwrap()
    }

    #[test]
    fn an_arm_push_draws_the_footprint_not_the_block() {
        let config = v1();
        let mut r = Renderer::new(W, H, &config).unwrap();
        let timing = Timing::new(
            Ur5::from_config(&config.robot).unwrap(),
            config.timing.clone(),
        )
        .unwrap();
        let band = config.scene.object_height;
        let empty = Scene {
            positions: Vec::new(),
            colors: Vec::new(),
            goals: scene().goals,
        };
        let dir = [0.0, 1.0];
        let (start, end) = ([-0.55, -0.35], [-0.55, 0.15]);
        // The arm at the sweep's middle IK sample, as the push's timing has it.
        let sweep = timing.push(start, end).unwrap();
        let trajectory::Path::Cartesian { samples, .. } = &sweep.sweep().unwrap().path else {
            panic!("a sweep is Cartesian");
        };
        let q = samples[samples.len() / 2];
        let tool = timing.robot().fk(&q).translation.vector;
        let at = [tool.x, tool.y];
        let footprint = Footprint::of(timing.robot(), &q, band);
        assert!(!footprint.is_empty());
        let block = crate::push::PusherRect::new(at, dir, &config.push);
        let push = |pusher| Overlay::Push {
            start,
            end,
            dir,
            pusher,
        };
        // The frames with and without the animated pusher differ by it alone.
        let still = render(&mut r, &empty, &[], &push(None));
        let moving = render(&mut r, &empty, &[], &push(Some(at)));
        // Pixel centres farther than this from an outline (m): past half the outline's
        // width and antialiasing.
        let clear = 2.0 / r.scale + f64::from(r.line(OVERLAY_M)) / r.scale;
        let (mut inside, mut block_only) = (0, 0);
        for row in 0..H {
            for col in 0..W {
                // The world point at this pixel's centre.
                let p = [
                    r.centre[0] + (f64::from(row) + 0.5 - f64::from(H) / 2.0) / r.scale,
                    r.centre[1] + (f64::from(col) + 0.5 - f64::from(W) / 2.0) / r.scale,
                ];
                let i = (row as usize * W as usize + col as usize) * 3;
                let (a, b) = (&still[i..i + 3], &moving[i..i + 3]);
                let d = footprint.signed_distance(p);
                // Each slice's outline is stroked, inside the footprint too.
                let off_outlines = footprint
                    .slices
                    .iter()
                    .all(|s| crate::footprint::polygon_signed_distance(&s.hull, p).abs() > clear);
                if d < 0.0 && off_outlines {
                    inside += 1;
                    // The pusher's translucent fill over whatever was there.
                    let alpha = f64::from(PUSHER_FILL.3) / 255.0;
                    let fill = [PUSHER_FILL.0, PUSHER_FILL.1, PUSHER_FILL.2];
                    let tinted = (0..3).all(|k| {
                        let want = f64::from(a[k]) * (1.0 - alpha) + f64::from(fill[k]) * alpha;
                        (f64::from(b[k]) - want).abs() <= 2.0
                    });
                    assert!(
                        tinted && a != b,
                        "{p:?} inside the footprint: {a:?} -> {b:?}"
                    );
                } else if d > clear && block.signed_distance(p) < 0.0 {
                    block_only += 1;
                    assert_eq!(a, b, "{p:?} in the block, off the footprint");
                }
            }
        }
        assert!(inside > 20 && block_only > 20, "{inside} {block_only}");
        // The paper's config draws the block there.
        let mut paper = Renderer::new(W, H, &Config::default()).unwrap();
        let still = render(&mut paper, &empty, &[], &push(None));
        let moving = render(&mut paper, &empty, &[], &push(Some(at)));
        let outside = [-0.55 + 0.5 * config.push.pusher_length - 0.01, -0.1];
        assert!(footprint.signed_distance(outside) > clear);
        assert_ne!(
            pixel(&paper, &still, outside),
            pixel(&paper, &moving, outside)
        );
    }

    #[test]
    fn pick_overlay_keeps_object_centres() {
        let config = Config::default();
        let mut r = Renderer::new(W, H, &config).unwrap();
        let s = scene();
        let plain = render(&mut r, &s, &[], &Overlay::None);
        let overlay = Overlay::Pick {
            from: [-0.6, -0.4],
            to: s.positions[0],
        };
        let picked = render(&mut r, &s, &[], &overlay);
        assert_ne!(plain, picked);
        assert!(is_red(pixel(&r, &picked, s.positions[0])));
    }

    #[test]
    fn rendering_is_deterministic_and_reuses_the_buffer() {
        let config = Config::default();
        let mut r = Renderer::new(W, H, &config).unwrap();
        let s = scene();
        let overlay = Overlay::Push {
            start: [-0.6, 0.1],
            end: [-0.4, 0.1],
            dir: [1.0, 0.0],
            pusher: Some([-0.5, 0.1]),
        };
        let mut out = Vec::new();
        r.render_rgb(&s, &arm(), &overlay, &mut out);
        let first = out.clone();
        let ptr = out.as_ptr();
        r.render_rgb(&s, &arm(), &overlay, &mut out);
        assert_eq!(first, out);
        assert_eq!(ptr, out.as_ptr());
        let mut other = Renderer::new(W, H, &config).unwrap();
        assert_eq!(first, render(&mut other, &s, &arm(), &overlay));
    }

    #[test]
    fn non_finite_input_is_skipped() {
        let config = Config::default();
        let mut r = Renderer::new(84, 84, &config).unwrap();
        let mut s = scene();
        s.positions[2] = [f64::NAN, 0.0];
        let overlay = Overlay::Push {
            start: [f64::NAN, 0.0],
            end: [-0.4, 0.1],
            dir: [f64::INFINITY, 0.0],
            pusher: None,
        };
        let frame = render(&mut r, &s, &arm(), &overlay);
        assert!(is_red(pixel(&r, &frame, s.positions[0])));
    }

    #[test]
    fn bad_sizes_are_rejected() {
        let config = Config::default();
        for (w, h) in [(0, 10), (10, 0), (MAX_SIZE + 1, 10), (10, MAX_SIZE + 1)] {
            assert_eq!(
                Renderer::new(w, h, &config).unwrap_err(),
                RenderError::BadSize {
                    width: w,
                    height: h
                }
            );
        }
        assert!(Renderer::new(1, MAX_SIZE, &config).is_ok());
    }
}
