//! The robot as a Foxglove scene, built from samples of the console: pure, no
//! I/O. Each group of the scene (an arm's commanded shape, its measured shape,
//! its clearance spheres, the plan, the trail, the targets) has a topic of its
//! own and each message on it holds the whole group, so that a viewer that
//! shows the latest message of each topic (after a seek, or joining late)
//! shows the whole robot. A group is sent again only when it has changed, and
//! every `KEYFRAME` anyway.
//!
//! Foxglove's units: metres, and quaternions. The robot's are millimetres.

use super::sample::{PlanSource, ViewSample};
use super::{Kind, ViewMessage, topic};
use crate::cables::{CableLengths, shape_from_lengths, straight_lengths};
use crate::console::said::Severity;
use crate::kinematics::{body, disks, forward, section_pose};
use crate::link::protocol::MOTORS;
use crate::math::{Pose, Rotation, Vec3};
use crate::motors::arm_motors;
use crate::profile::{Arm, Profile, Tool};
use crate::shape::{ArmShape, CABLES, SECTIONS};
use foxglove::Encode;
use foxglove::messages::{
    ArrowPrimitive, Color, CylinderPrimitive, FrameTransform, FrameTransforms, LinePrimitive, Log, Point3, Quaternion,
    SceneEntity, SceneEntityDeletion, SceneUpdate, SpherePrimitive, Timestamp, Vector3, line_primitive, log,
    scene_entity_deletion,
};
use serde::Serialize;
use std::collections::VecDeque;

/// The frame every entity is drawn in: the robot's.
pub const ROBOT_FRAME: &str = "robot";
/// Every group is sent again this often (ns) even when unchanged.
const KEYFRAME: u64 = 5_000_000_000;
/// The profile has no disk thickness: the disks are drawn this thick, mm.
pub const DISK_THICKNESS_MM: f64 = 3.0;
/// The measured tool point's trail: a point when it has moved this far, mm,
/// and this many points at most.
const TRAIL_STEP_MM: f64 = 0.2;
const TRAIL_POINTS: usize = 20_000;
const TRAIL_PIECE: usize = 200;
/// An arm's drawing goes out again when a section's end or its tool has
/// moved this far (mm) since it was last sent: what a viewer can see. A cut
/// at 2 mm/s is drawn 4 times a second, a rapid move 30 times.
const VISIBLE_MM: f64 = 0.5;
/// The clearance spheres at most this often (ns).
const CLEARANCE_EVERY: u64 = 200_000_000;
/// The frames count as changed when a section's bend moves this much, rad (a
/// micrometre at the tip): they carry the exact pose.
const CHANGED: f64 = 1e-6;

const MM: f64 = 1e-3;

/// The names of an arm's frames: `left/base`, `left/section_1` ... `left/tool`,
/// and the measured shape's `left/measured/section_1` ... `left/measured/tool`.
pub fn frame_name(arm: &str, measured: bool, part: &str) -> String {
    if measured { format!("{arm}/measured/{part}") } else { format!("{arm}/{part}") }
}

fn color(r: f64, g: f64, b: f64, a: f64) -> Option<Color> {
    Some(Color { r, g, b, a })
}

/// The commanded shape: steel blue, solid; the measured one: orange, see-through.
fn shape_color(measured: bool) -> Option<Color> {
    if measured { color(1.0, 0.55, 0.1, 0.45) } else { color(0.25, 0.5, 0.9, 0.95) }
}

fn vector(v: &Vec3) -> Vector3 {
    Vector3 { x: v.x * MM, y: v.y * MM, z: v.z * MM }
}

fn point(v: &Vec3) -> Point3 {
    Point3 { x: v.x * MM, y: v.y * MM, z: v.z * MM }
}

fn quaternion(r: &Rotation) -> Quaternion {
    Quaternion { x: r.i, y: r.j, z: r.k, w: r.w }
}

fn pose(p: &Pose) -> Option<foxglove::messages::Pose> {
    Some(foxglove::messages::Pose {
        position: Some(vector(&p.translation.vector)),
        orientation: Some(quaternion(&p.rotation)),
    })
}

fn timestamp(ns: u64) -> Option<Timestamp> {
    let sec = u32::try_from(ns / 1_000_000_000).unwrap_or(u32::MAX);
    Some(Timestamp::new(sec, (ns % 1_000_000_000) as u32))
}

fn transform(time: u64, parent: String, child: String, p: &Pose) -> FrameTransform {
    FrameTransform {
        timestamp: timestamp(time),
        parent_frame_id: parent,
        child_frame_id: child,
        translation: Some(vector(&p.translation.vector)),
        rotation: Some(quaternion(&p.rotation)),
    }
}

/// Every frame of the robot: each arm's base in the robot frame, each
/// section's end in the one below it, the tool in the tip section's end,
/// for the commanded shape and, where known, the measured one.
pub fn frames(profile: &Profile, time: u64, shapes: &[(ArmShape, Option<ArmShape>)]) -> FrameTransforms {
    let mut transforms = Vec::new();
    for (arm, (commanded, measured)) in profile.arms.iter().zip(shapes) {
        let base = frame_name(&arm.name, false, "base");
        transforms.push(transform(time, ROBOT_FRAME.into(), base.clone(), &arm.t_robot_base));
        for (shape, is_measured) in [(Some(commanded), false), (measured.as_ref(), true)] {
            let Some(shape) = shape else { continue };
            let mut parent = base.clone();
            for (i, section) in arm.sections.iter().enumerate() {
                let child = frame_name(&arm.name, is_measured, &format!("section_{}", i + 1));
                let p = section_pose(section.length, f64::from(section.segments), shape.uv(i));
                transforms.push(transform(time, parent, child.clone(), &p));
                parent = child;
            }
            transforms.push(transform(time, parent, frame_name(&arm.name, is_measured, "tool"), &arm.t_tip_tool));
        }
    }
    FrameTransforms { transforms }
}

fn entity(time: u64, id: String) -> SceneEntity {
    SceneEntity { timestamp: timestamp(time), frame_id: ROBOT_FRAME.into(), id, ..SceneEntity::default() }
}

/// A rotation that turns z onto `direction` (any length but zero).
fn z_onto(direction: &Vec3) -> Rotation {
    Rotation::rotation_between(&Vec3::z(), direction)
        .unwrap_or_else(|| Rotation::from_axis_angle(&Vec3::x_axis(), std::f64::consts::PI))
}

/// One arm in one shape: its disks (cylinders at their diameters, at their
/// pitch along the backbone), its tool's body and, for the commanded shape,
/// its nine cables threaded through the disks' holes.
pub fn arm_entities(arm: &Arm, shape: &ArmShape, measured: bool, time: u64) -> Vec<SceneEntity> {
    let which = if measured { "measured" } else { "commanded" };
    let all = disks(arm, shape);
    let mut body_entity = entity(time, format!("{}/{which}/body", arm.name));
    body_entity.cylinders = all
        .iter()
        .map(|d| CylinderPrimitive {
            pose: pose(&d.t_robot_disk),
            size: Some(Vector3 { x: 2.0 * d.radius * MM, y: 2.0 * d.radius * MM, z: DISK_THICKNESS_MM * MM }),
            bottom_scale: 1.0,
            top_scale: 1.0,
            color: shape_color(measured),
        })
        .collect();
    // The tool's body: from the last disk to the tool point, as wide as the
    // clearance takes it.
    let tip = forward(arm, shape);
    let last = all.last().map_or(arm.t_robot_base.translation.vector, |d| d.t_robot_disk.translation.vector);
    let axis = tip.tool.translation.vector - last;
    if axis.norm() > 1e-9 {
        let centre = Pose::from_parts((last + axis * 0.5).into(), z_onto(&axis));
        let tool_color = match arm.tool {
            Tool::Grinder => color(0.8, 0.2, 0.2, if measured { 0.45 } else { 0.95 }),
            Tool::Gripper => color(0.3, 0.7, 0.3, if measured { 0.45 } else { 0.95 }),
            Tool::None => shape_color(measured),
        };
        body_entity.cylinders.push(CylinderPrimitive {
            pose: pose(&centre),
            size: Some(Vector3 { x: 2.0 * arm.tool_radius * MM, y: 2.0 * arm.tool_radius * MM, z: axis.norm() * MM }),
            bottom_scale: 1.0,
            top_scale: 0.6,
            color: tool_color,
        });
    }
    let mut out = vec![body_entity];
    if !measured {
        let mut cables = entity(time, format!("{}/commanded/cables", arm.name));
        let last_disk =
            |section: usize| 1 + arm.sections[..=section].iter().map(|s| s.segments as usize).sum::<usize>();
        cables.lines = arm
            .cables
            .iter()
            .map(|c| {
                let hole = Vec3::new(c.radius * c.direction.x, c.radius * c.direction.y, 0.0);
                LinePrimitive {
                    r#type: line_primitive::Type::LineStrip as i32,
                    pose: pose(&Pose::identity()),
                    thickness: 0.8 * MM,
                    scale_invariant: false,
                    points: all[..last_disk(c.section).min(all.len())]
                        .iter()
                        .map(|d| point(&(d.t_robot_disk * nalgebra::Point3::from(hole)).coords))
                        .collect(),
                    color: color(0.15, 0.15, 0.15, 1.0),
                    ..LinePrimitive::default()
                }
            })
            .collect();
        out.push(cables);
    }
    out
}

/// The spheres the arm-to-arm clearance keeps apart, each drawn half the
/// margin wider than its body: two that touch are at the margin, two that
/// overlap are closer than it.
pub fn clearance_entity(arm: &Arm, shape: &ArmShape, margin: f64, time: u64) -> SceneEntity {
    let mut e = entity(time, format!("{}/clearance", arm.name));
    e.spheres = body(arm, shape)
        .iter()
        .map(|s| {
            let d = 2.0 * (s.radius + margin / 2.0) * MM;
            SpherePrimitive {
                pose: pose(&Pose::from_parts(s.centre.coords.into(), Rotation::identity())),
                size: Some(Vector3 { x: d, y: d, z: d }),
                color: color(0.6, 0.6, 0.6, 0.12),
            }
        })
        .collect();
    e
}

fn strip(points: impl IntoIterator<Item = Vec3>, thickness_mm: f64, c: Option<Color>) -> LinePrimitive {
    LinePrimitive {
        r#type: line_primitive::Type::LineStrip as i32,
        pose: pose(&Pose::identity()),
        thickness: thickness_mm * MM,
        scale_invariant: false,
        points: points.into_iter().map(|p| point(&p)).collect(),
        color: c,
        ..LinePrimitive::default()
    }
}

/// The loaded plan's tool path: a line per arm and stage.
pub fn plan_entity(profile: &Profile, points: &[(usize, usize, Vec3)], time: u64) -> SceneEntity {
    let mut e = entity(time, "plan".into());
    let mut runs: Vec<((usize, usize), Vec<Vec3>)> = Vec::new();
    for &(arm, stage, p) in points {
        match runs.last_mut() {
            Some((key, line)) if *key == (arm, stage) => line.push(p),
            _ => runs.push(((arm, stage), vec![p])),
        }
    }
    for ((arm, _), line) in runs {
        if arm < profile.arms.len() {
            e.lines.push(strip(line, 0.6, color(0.1, 0.65, 0.2, 1.0)));
        }
    }
    e
}

/// The measured tool point's trail, in pieces: each piece an entity of its
/// own (`trail/left/3`), so that only the piece being drawn goes out again
/// and a viewer keeps the rest. Pieces past `TRAIL_POINTS` are deleted.
#[derive(Debug, Clone, Default)]
pub struct Trail {
    pieces: VecDeque<(u64, Vec<Vec3>)>,
    next: u64,
    /// Pieces dropped since last sent, by id.
    dropped: Vec<u64>,
    cleared: bool,
}

impl Trail {
    /// Add the tool point where it has moved far enough; true if added.
    fn add(&mut self, tip: Vec3) -> bool {
        if self.pieces.back().and_then(|(_, p)| p.last()).is_some_and(|last| (last - tip).norm() < TRAIL_STEP_MM) {
            return false;
        }
        match self.pieces.back_mut() {
            Some((_, piece)) if piece.len() < TRAIL_PIECE => piece.push(tip),
            _ => {
                // A new piece starts where the last ended, so the line is unbroken.
                let start = self.pieces.back().and_then(|(_, p)| p.last().copied());
                self.pieces.push_back((self.next, start.into_iter().chain([tip]).collect()));
                self.next += 1;
            }
        }
        while self.pieces.len() * TRAIL_PIECE > TRAIL_POINTS {
            if let Some((id, _)) = self.pieces.pop_front() {
                self.dropped.push(id);
            }
        }
        true
    }

    fn clear(&mut self) {
        self.pieces.clear();
        self.dropped.clear();
        self.cleared = true;
    }

    /// The trail's update for arm `arm`: its last piece (or, with `all`, every
    /// piece), and the deletions of pieces dropped or cleared.
    fn update(&mut self, arm: &str, all: bool, time: u64) -> (Vec<SceneEntity>, Vec<SceneEntityDeletion>) {
        let id = |n: u64| format!("trail/{arm}/{n}");
        let mut deletions: Vec<SceneEntityDeletion> = self
            .dropped
            .drain(..)
            .map(|n| SceneEntityDeletion {
                timestamp: timestamp(time),
                r#type: scene_entity_deletion::Type::MatchingId as i32,
                id: id(n),
            })
            .collect();
        if std::mem::take(&mut self.cleared) {
            deletions.push(SceneEntityDeletion {
                timestamp: timestamp(time),
                r#type: scene_entity_deletion::Type::All as i32,
                id: String::new(),
            });
        }
        let pieces = if all { self.pieces.len() } else { self.pieces.len().min(1) };
        let entities = self
            .pieces
            .iter()
            .skip(self.pieces.len() - pieces)
            .map(|(n, points)| {
                let mut e = entity(time, id(*n));
                e.lines = vec![strip(points.iter().copied(), 0.6, color(0.75, 0.1, 0.75, 1.0))];
                e
            })
            .collect();
        (entities, deletions)
    }
}

/// Each arm's jog target (an arrow along the tool axis asked for) and the
/// run's planned point now (a sphere).
pub fn target_entity(targets: &[Pose], planned: Option<Vec3>, time: u64) -> SceneEntity {
    let mut e = entity(time, "target".into());
    e.arrows = targets
        .iter()
        .map(|t| ArrowPrimitive {
            // An arrow points along its pose's x: turn x onto the tool axis (z).
            pose: pose(&(t * Rotation::from_axis_angle(&Vec3::y_axis(), -std::f64::consts::FRAC_PI_2))),
            shaft_length: 20.0 * MM,
            shaft_diameter: 1.5 * MM,
            head_length: 6.0 * MM,
            head_diameter: 4.0 * MM,
            color: color(0.95, 0.8, 0.1, 1.0),
        })
        .collect();
    if let Some(p) = planned {
        e.spheres.push(SpherePrimitive {
            pose: pose(&Pose::from_parts(p.into(), Rotation::identity())),
            size: Some(Vector3 { x: 4.0 * MM, y: 4.0 * MM, z: 4.0 * MM }),
            color: color(0.1, 0.65, 0.2, 1.0),
        });
    }
    e
}

/// The plotted numbers, at the scene's rate.
#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq, schemars::JsonSchema)]
pub struct ViewPlot {
    /// Seconds since the UNIX epoch, for plots against it.
    pub time_s: f64,
    pub arms: Vec<ArmPlot>,
    /// Commanded - measured position, counts, by motor id - 1.
    pub following_counts: Vec<i64>,
    pub spindle_rpm: f64,
    pub spindle_measured_rpm: Option<f64>,
    pub round_trip_ms: Option<f64>,
    pub sent: u64,
    pub received: u64,
    pub lost: u64,
    /// Lost over lost and received, percent.
    pub loss_percent: f64,
    pub armed: bool,
    pub pack_state: Option<String>,
}

#[derive(Debug, Clone, Serialize, serde::Deserialize, PartialEq, schemars::JsonSchema)]
pub struct ArmPlot {
    pub name: String,
    /// Cable lengths, commanded and measured, mm, in the profile's cable order.
    pub cable_commanded_mm: Vec<f64>,
    pub cable_measured_mm: Vec<f64>,
    /// Tool point, commanded and measured, mm, robot frame.
    pub tip_commanded_mm: [f64; 3],
    pub tip_measured_mm: Option<[f64; 3]>,
    /// Distance between them, mm.
    pub tip_error_mm: Option<f64>,
}

/// What was sent last of one group: its content's key and when.
#[derive(Debug, Clone, Default)]
struct Sent<K> {
    key: Option<K>,
    at: u64,
}

impl<K> Sent<K> {
    /// Whether `key` is to be sent at `time`: changed, a keyframe due, or all asked for.
    fn due(&mut self, key: K, time: u64, all: bool, same: impl Fn(&K, &K) -> bool) -> bool {
        self.due_every(key, time, all, 0, same)
    }

    /// The same, a change sent at most every `every` ns.
    fn due_every(&mut self, key: K, time: u64, all: bool, every: u64, same: impl Fn(&K, &K) -> bool) -> bool {
        let since = time.saturating_sub(self.at);
        let changed = self.key.as_ref().is_none_or(|k| !same(k, &key)) && since >= every;
        let due = all || changed || since >= KEYFRAME || time < self.at;
        if due {
            self.key = Some(key);
            self.at = time;
        }
        due
    }
}

/// Where an arm's shape puts its sections' ends and its tool: what a viewer
/// sees move.
fn landmarks(arm: &Arm, shape: &ArmShape) -> Vec<Vec3> {
    let f = forward(arm, shape);
    f.section_end.iter().map(|p| p.translation.vector).chain([f.tool.translation.vector]).collect()
}

/// Whether two sets of shapes give the same frames, to a micrometre at the tip.
fn same_shapes(a: &[(ArmShape, Option<ArmShape>)], b: &[(ArmShape, Option<ArmShape>)]) -> bool {
    let same = |x: &ArmShape, y: &ArmShape| (0..SECTIONS).all(|i| (x.uv(i) - y.uv(i)).abs().max() < CHANGED);
    a.len() == b.len()
        && a.iter().zip(b).all(|((ca, ma), (cb, mb))| {
            same(ca, cb)
                && match (ma, mb) {
                    (Some(x), Some(y)) => same(x, y),
                    (None, None) => true,
                    _ => false,
                }
        })
}

/// Whether the targets and the planned point are where they were, to a micrometre.
fn same_targets(a: &(Vec<Pose>, Option<Vec3>), b: &(Vec<Pose>, Option<Vec3>)) -> bool {
    let near = |x: &Vec3, y: &Vec3| (x - y).norm() < 1e-3;
    a.0.len() == b.0.len()
        && a.0.iter().zip(&b.0).all(|(x, y)| {
            near(&x.translation.vector, &y.translation.vector) && x.rotation.angle_to(&y.rotation) < CHANGED
        })
        && match (&a.1, &b.1) {
            (Some(x), Some(y)) => near(x, y),
            (None, None) => true,
            _ => false,
        }
}

/// An arm's drawing as sent: its shape and its landmarks (none: not drawn).
type Drawn = Option<(ArmShape, Vec<Vec3>)>;

/// Whether two drawings of an arm look the same: none, or every landmark
/// within `VISIBLE_MM`.
fn looks_same(a: &Drawn, b: &Drawn) -> bool {
    match (a, b) {
        (Some((_, a)), Some((_, b))) => a.iter().zip(b).all(|(p, q)| (p - q).norm() < VISIBLE_MM),
        (None, None) => true,
        _ => false,
    }
}

/// Per arm: its cable motors (and their indices in the positions), and its
/// cables' straight lengths.
struct Cables {
    index: [usize; CABLES],
    straight: CableLengths,
    motor: [crate::profile::Motor; CABLES],
}

/// Builds the scene's messages from samples, keeping what it needs between
/// them: the fits to the commanded cables, the trail, what each group last sent.
pub struct Scene {
    profile: std::sync::Arc<Profile>,
    cables: Vec<Option<Cables>>,
    commanded: Vec<ArmShape>,
    trails: Vec<Trail>,
    sent_arms: Vec<[Sent<Drawn>; 2]>,
    sent_clearance: Vec<Sent<Drawn>>,
    sent_plan: Sent<usize>,
    sent_trail: Sent<usize>,
    sent_target: Sent<(Vec<Pose>, Option<Vec3>)>,
    sent_frames: Sent<Vec<(ArmShape, Option<ArmShape>)>>,
    plan_points: Vec<(usize, usize, Vec3)>,
    trail_points: usize,
    last_time: u64,
    said: u64,
    all: bool,
}

impl Scene {
    pub fn new(profile: std::sync::Arc<Profile>) -> Scene {
        let cables = profile
            .arms
            .iter()
            .map(|a| {
                let motors = arm_motors(&profile, a)?;
                Some(Cables {
                    index: std::array::from_fn(|c| usize::from(motors[c].id) - 1),
                    straight: straight_lengths(a),
                    motor: std::array::from_fn(|c| *motors[c]),
                })
            })
            .collect();
        let n = profile.arms.len();
        Scene {
            commanded: profile.arms.iter().map(|a| a.home).collect(),
            cables,
            trails: vec![Trail::default(); n],
            sent_arms: (0..n).map(|_| [Sent::default(), Sent::default()]).collect(),
            sent_clearance: (0..n).map(|_| Sent::default()).collect(),
            sent_plan: Sent::default(),
            sent_trail: Sent::default(),
            sent_target: Sent::default(),
            sent_frames: Sent::default(),
            plan_points: Vec::new(),
            trail_points: 0,
            last_time: 0,
            said: 0,
            all: true,
            profile,
        }
    }

    /// Send every group with the next sample (a viewer has just subscribed).
    pub fn send_all(&mut self) {
        self.all = true;
    }

    /// Cable lengths of arm `i` from motor positions, mm.
    fn lengths(&self, i: usize, positions: &[i32; MOTORS]) -> Option<CableLengths> {
        let c = self.cables.get(i)?.as_ref()?;
        Some(CableLengths::from_fn(|k, _| c.straight[k] + c.motor[k].change_mm(i64::from(positions[c.index[k]]))))
    }

    /// The scene's messages for one sample: the frames and plot always, each
    /// group when it has changed or is due.
    pub fn update(&mut self, s: &ViewSample) -> Vec<ViewMessage> {
        let t = s.time_ns;
        let all = std::mem::take(&mut self.all);
        if t < self.last_time {
            // A replay sought backwards: the trail is of another time.
            for trail in &mut self.trails {
                trail.clear();
            }
            self.trail_points = 0;
        }
        self.last_time = t;
        let profile = self.profile.clone();
        let mut out = Vec::new();
        let mut shapes = Vec::new();
        for (i, arm) in profile.arms.iter().enumerate() {
            let Some(sample) = s.arms.get(i) else { continue };
            // What the cables are driven to, fitted from the commanded counts
            // (starting from the last fit, or the goal).
            if let Some(lengths) = self.lengths(i, &s.commanded) {
                let (fit, _) = shape_from_lengths(arm, &lengths, &self.commanded[i]);
                self.commanded[i] = fit;
            } else {
                self.commanded[i] = sample.goal;
            }
            shapes.push((self.commanded[i], sample.measured));
            if let Some(measured) = &sample.measured {
                let tip = forward(arm, measured).tool.translation.vector;
                if self.trails[i].add(tip) {
                    self.trail_points += 1;
                }
            }
        }
        if self.sent_frames.due(shapes.clone(), t, all, |a, b| same_shapes(a, b)) {
            out.push(ViewMessage::encode(
                topic::FRAMES.into(),
                Kind::FrameTransforms,
                t,
                &frames(&profile, t, &shapes),
            ));
        }
        for (i, arm) in profile.arms.iter().enumerate() {
            let Some(&(commanded, measured)) = shapes.get(i) else { continue };
            let drawn = Some((commanded, landmarks(arm, &commanded)));
            let keys = [drawn.clone(), measured.map(|sh| (sh, landmarks(arm, &sh)))];
            for (k, (shape, key)) in [Some(commanded), measured].into_iter().zip(keys).enumerate() {
                if !self.sent_arms[i][k].due(key, t, all, looks_same) {
                    continue;
                }
                let measured = k == 1;
                let update = SceneUpdate {
                    deletions: Vec::new(),
                    entities: shape.map(|sh| arm_entities(arm, &sh, measured, t)).unwrap_or_default(),
                };
                let topic = topic::arm(&arm.name, if measured { "measured" } else { "commanded" });
                out.push(ViewMessage::encode(topic, Kind::SceneUpdate, t, &update));
            }
            if self.sent_clearance[i].due_every(drawn, t, all, CLEARANCE_EVERY, looks_same) {
                let update = SceneUpdate {
                    deletions: Vec::new(),
                    entities: vec![clearance_entity(arm, &commanded, profile.clearance_margin, t)],
                };
                out.push(ViewMessage::encode(topic::arm(&arm.name, "clearance"), Kind::SceneUpdate, t, &update));
            }
        }
        let plan_id = s.plan.as_ref().map_or(0, PlanSource::identity);
        if self.sent_plan.due(plan_id, t, all, |a, b| a == b) {
            self.plan_points = s.plan.as_ref().map(PlanSource::points).unwrap_or_default();
            let update =
                SceneUpdate { deletions: Vec::new(), entities: vec![plan_entity(&profile, &self.plan_points, t)] };
            out.push(ViewMessage::encode(topic::PLAN.into(), Kind::SceneUpdate, t, &update));
        }
        if self.sent_trail.due(self.trail_points, t, all, |a, b| a == b) {
            let mut update = SceneUpdate::default();
            for (arm, trail) in profile.arms.iter().zip(&mut self.trails) {
                let (entities, deletions) = trail.update(&arm.name, all, t);
                update.entities.extend(entities);
                update.deletions.extend(deletions);
            }
            out.push(ViewMessage::encode(topic::TRAIL.into(), Kind::SceneUpdate, t, &update));
        }
        let targets: Vec<Pose> =
            s.arms.iter().map(|a| Pose::from_parts(a.target.position.into(), a.target.rotation)).collect();
        let planned = s.planned.map(|(_, p)| p);
        if self.sent_target.due((targets.clone(), planned), t, all, same_targets) {
            let update = SceneUpdate { deletions: Vec::new(), entities: vec![target_entity(&targets, planned, t)] };
            out.push(ViewMessage::encode(topic::TARGET.into(), Kind::SceneUpdate, t, &update));
        }
        out.push(ViewMessage::json(topic::PLOT.into(), Kind::Plot, t, &self.plot(s, &shapes)));
        // Messages said since the last sample, as the viewer's log.
        let fresh = usize::try_from(s.said.saturating_sub(self.said)).unwrap_or(usize::MAX).min(s.messages.len());
        self.said = s.said;
        for (_, said) in &s.messages[s.messages.len() - fresh..] {
            // The level the console said it with.
            let level = match said.severity {
                Severity::Fault => log::Level::Error,
                Severity::Warning => log::Level::Warning,
                Severity::Info => log::Level::Info,
            };
            let message = Log {
                timestamp: timestamp(t),
                level: level as i32,
                message: said.text.clone(),
                name: "tendon console".into(),
                ..Log::default()
            };
            out.push(ViewMessage::encode(topic::LOG.into(), Kind::Log, t, &message));
        }
        out
    }

    fn plot(&self, s: &ViewSample, shapes: &[(ArmShape, Option<ArmShape>)]) -> ViewPlot {
        let arms = self
            .profile
            .arms
            .iter()
            .enumerate()
            .filter_map(|(i, arm)| {
                let &(commanded, measured) = shapes.get(i)?;
                let cable =
                    |p: &[i32; MOTORS]| self.lengths(i, p).map(|l| l.iter().copied().collect()).unwrap_or_default();
                let tip = forward(arm, &commanded).tool.translation.vector;
                let measured_tip = measured.map(|m| forward(arm, &m).tool.translation.vector);
                Some(ArmPlot {
                    name: arm.name.clone(),
                    cable_commanded_mm: cable(&s.commanded),
                    cable_measured_mm: s.measured.as_ref().map(cable).unwrap_or_default(),
                    tip_commanded_mm: [tip.x, tip.y, tip.z],
                    tip_measured_mm: measured_tip.map(|m| [m.x, m.y, m.z]),
                    tip_error_mm: measured_tip.map(|m| (m - tip).norm()),
                })
            })
            .collect();
        let heard = s.lost + s.received;
        ViewPlot {
            time_s: s.time_ns as f64 * 1e-9,
            arms,
            following_counts: match &s.measured {
                Some(m) => (0..MOTORS).map(|k| i64::from(s.commanded[k]) - i64::from(m[k])).collect(),
                None => Vec::new(),
            },
            spindle_rpm: s.spindle_rpm,
            spindle_measured_rpm: s.spindle_measured_rpm,
            round_trip_ms: s.round_trip_ms,
            sent: s.sent,
            received: s.received,
            lost: s.lost,
            loss_percent: if heard > 0 { 100.0 * s.lost as f64 / heard as f64 } else { 0.0 },
            armed: s.armed,
            pack_state: s.pack_state.clone(),
        }
    }
}

/// The encoded message's bytes, for a type of the SDK's schemas.
pub(super) fn encoded(message: &impl Encode) -> Vec<u8> {
    let mut buf = Vec::with_capacity(message.encoded_len().unwrap_or(1024));
    // Encoding into a growing Vec cannot run out of room.
    let _ = message.encode(&mut buf);
    buf
}
