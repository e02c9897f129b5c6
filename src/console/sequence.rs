//! A loaded sequence in the console: its plan, where the run is on it, and
//! how closely the measured tip follows the planned one (the seed's Fig. 16b).
//! Pure: the console's setpoint stream advances it, and nothing here does I/O.

use crate::ik::Target;
use crate::kinematics::tool_pose;
use crate::path::plan::lerp;
use crate::path::{Act, Plan, Sequence};
use crate::profile::Profile;
use crate::shape::ArmShape;
use std::sync::Arc;

/// Speed overrides, percent of each stage's feed.
pub const OVERRIDES: [u32; 3] = [25, 50, 100];
/// How far (mm) the measured tip may be from the plan when a run resumes.
pub const RESUME_TOLERANCE: f64 = 1.0;
/// How far the measured tool may be turned from the plan's when a run
/// resumes, degrees: the move back onto the plan turns a running tool no more.
pub const RESUME_ANGLE: f64 = 1.0;
/// How far any cable may be from the plan's length when a run resumes, mm:
/// the same tool pose by another shape of the sections is another arm. A
/// jog within the tip's tolerance re-shapes the sections too (a 0.5 mm jog
/// moved a cable 1.2 mm), and the move back onto the plan is planned and
/// checked: this only refuses an arm bent otherwise.
pub const RESUME_CABLE: f64 = 3.0;

#[derive(Debug, Clone, PartialEq)]
pub enum RunState {
    /// Loaded, not started.
    Ready,
    /// Loaded, and its preflight failed: it will not run.
    Failed,
    Running,
    /// Paused by the operator, or halted (with why) by a stop, a fault or a lost link.
    Paused {
        halted: Option<String>,
    },
    Finished,
    Aborted,
}

impl RunState {
    pub fn name(&self) -> &'static str {
        match self {
            RunState::Ready => "READY",
            RunState::Failed => "FAILED",
            RunState::Running => "RUNNING",
            RunState::Paused { halted: None } => "PAUSED",
            RunState::Paused { halted: Some(_) } => "HALTED",
            RunState::Finished => "FINISHED",
            RunState::Aborted => "ABORTED",
        }
    }
}

/// Planned against measured tip of the moving arm.
#[derive(Debug, Clone, Default)]
pub struct Tracking {
    pub count: usize,
    pub sum: f64,
    pub max: f64,
    pub last: f64,
}

impl Tracking {
    pub fn mean(&self) -> f64 {
        if self.count == 0 { 0.0 } else { self.sum / self.count as f64 }
    }
}

#[derive(Debug, Clone)]
pub struct SequenceRun {
    pub path: String,
    // Shared, not copied: the screen copies the console every frame, and a long
    // cut's plan runs to megabytes.
    pub sequence: Arc<Sequence>,
    pub plan: Arc<Plan>,
    /// The shapes the plan starts from.
    pub start: Vec<ArmShape>,
    /// Seconds into the plan.
    pub clock: f64,
    pub state: RunState,
    /// +1 forwards, -1 back (stepping back).
    pub direction: f64,
    /// Pause when the clock reaches this (stepping).
    pub stop_at: Option<f64>,
    /// Index into `OVERRIDES`.
    pub speed: usize,
    /// The clock's rate now, plan seconds per second (it ramps to the override).
    pub rate: f64,
    /// Asked to pause: the clock slows to rest, then the run is paused.
    pub pausing: bool,
    /// Asked to abort while moving: it pauses, and then the run ends.
    pub aborting: bool,
    /// Events already done.
    pub next_event: usize,
    pub tracking: Tracking,
    /// Its preflight failed from where the arms were, and passes from home.
    pub from_home_passes: bool,
    /// For each plan point, the one before it on the same arm (the stream asks
    /// a thousand times a second).
    previous: Arc<Vec<Option<usize>>>,
}

/// Where the plan has an arm at one moment.
#[derive(Debug, Clone, Copy)]
pub struct Place {
    pub arm: usize,
    pub stage: usize,
    /// Index of the plan point the arm is moving towards.
    pub point: usize,
    pub shape: ArmShape,
    pub target: Target,
}

impl SequenceRun {
    pub fn new(path: String, sequence: Sequence, plan: Plan, start: Vec<ArmShape>) -> Self {
        let state = if plan.passed() { RunState::Ready } else { RunState::Failed };
        let mut last: Vec<Option<usize>> = vec![None; start.len()];
        let previous =
            plan.points.iter().enumerate().map(|(i, p)| last.get_mut(p.arm).and_then(|l| l.replace(i))).collect();
        SequenceRun {
            previous: Arc::new(previous),
            path,
            sequence: Arc::new(sequence),
            plan: Arc::new(plan),
            start,
            clock: 0.0,
            state,
            from_home_passes: false,
            direction: 1.0,
            stop_at: None,
            speed: OVERRIDES.len() - 1,
            rate: 0.0,
            pausing: false,
            aborting: false,
            next_event: 0,
            tracking: Tracking::default(),
        }
    }

    /// Whether a failed preflight passes from the arms' home shapes, planned
    /// off the real-time path: then homing, not editing the file, is the fix.
    pub fn passes_from_home(profile: &Profile, sequence: &Sequence, plan: &Plan, start: &[ArmShape]) -> bool {
        let home: Vec<ArmShape> = profile.arms.iter().map(|a| a.home).collect();
        let at_home = start.len() == home.len() && start.iter().zip(&home).all(|(s, h)| (s.0 - h.0).amax() < 1e-9);
        !plan.passed() && !at_home && crate::path::Planner::new(profile).plan_from(sequence, &home).passed()
    }

    pub fn override_percent(&self) -> u32 {
        OVERRIDES[self.speed]
    }

    /// The plan's place at `time`: between two points of one arm, by time.
    pub fn place(&self, profile: &Profile, time: f64) -> Option<Place> {
        let points = &self.plan.points;
        if points.is_empty() {
            return None;
        }
        // The first point at or after `time`.
        let i = points.partition_point(|p| p.time < time).min(points.len() - 1);
        let p = &points[i];
        // Its predecessor on the same arm, or where that arm started.
        let before = self.previous.get(i).copied().flatten().map(|j| &points[j]);
        // The arm moves towards `p` only once the previous point (of any arm)
        // has been reached: arms take turns, and an arm that waited while the
        // other moved starts from where it waited, not part of the way there.
        let previous_end = if i > 0 { points[i - 1].time } else { 0.0 };
        let (t0, s0) = match before {
            Some(q) => (q.time.max(previous_end), q.shape),
            None => (previous_end, self.start[p.arm]),
        };
        let f = if p.time > t0 { ((time - t0) / (p.time - t0)).clamp(0.0, 1.0) } else { 1.0 };
        let shape = lerp(&s0, &p.shape, f);
        let arm = profile.arms.get(p.arm)?;
        Some(Place { arm: p.arm, stage: p.stage, point: i, shape, target: Target::from_pose(&tool_pose(arm, &shape)) })
    }

    /// Where the plan has arm `arm` at `time`: on its way if it is the arm the
    /// plan moves then, else where its last point left it (or where it started).
    pub fn shape_of(&self, profile: &Profile, arm: usize, time: f64) -> Option<ArmShape> {
        if let Some(place) = self.place(profile, time)
            && place.arm == arm
        {
            return Some(place.shape);
        }
        let points = &self.plan.points;
        let passed = points.partition_point(|p| p.time <= time);
        points[..passed].iter().rev().find(|p| p.arm == arm).map(|p| p.shape).or_else(|| self.start.get(arm).copied())
    }

    /// The times of the file's own waypoints (not the points the planner
    /// added between them): where a step stops.
    pub fn waypoint_times(&self) -> impl Iterator<Item = f64> + '_ {
        self.plan.points.iter().filter(|p| p.waypoint.is_some()).map(|p| p.time)
    }

    /// Move the clock on by `dt` of the stream in the run's direction, at the
    /// run's rate: the speed override, reached and left at no more than
    /// `clock_accel` (plan seconds per second, per second) so that a pause, a
    /// step's stop or a change of override never changes a cable's speed in
    /// one tick; a step brakes to arrive at rest exactly on its point. Returns
    /// the actions whose time was passed going forwards.
    pub fn advance(&mut self, dt: f64, clock_accel: f64) -> Vec<Act> {
        let end = self.plan.total_time;
        // Where the clock must come to rest, if it must.
        let rest = match self.stop_at {
            Some(stop) => Some((stop - self.clock).abs()),
            None if self.direction < 0.0 => Some(self.clock),
            None => None,
        };
        let cruise = if self.pausing { 0.0 } else { f64::from(self.override_percent()) / 100.0 };
        let brake = rest.map_or(f64::INFINITY, |r| (2.0 * clock_accel * r).sqrt());
        let wanted = cruise.min(brake);
        let most = clock_accel * dt;
        self.rate = (self.rate + (wanted - self.rate).clamp(-most, most)).max(0.0);
        let mut next = self.clock + self.direction * self.rate * dt;
        let mut arrived = false;
        if let Some(stop) = self.stop_at
            && (self.direction > 0.0 && next >= stop || self.direction < 0.0 && next <= stop)
        {
            next = stop;
            arrived = true;
        }
        next = next.clamp(0.0, end);
        let mut acts = Vec::new();
        if self.direction > 0.0 {
            while let Some(e) = self.plan.events.get(self.next_event) {
                if e.time > next {
                    break;
                }
                acts.push(e.act);
                self.next_event += 1;
            }
        }
        // Going back, actions are not undone, and going forward again does not repeat them.
        self.clock = next;
        if next >= end && self.direction > 0.0 {
            self.state = RunState::Finished;
            self.stop_at = None;
        } else if arrived || (next <= 0.0 && self.direction < 0.0) || (self.pausing && self.rate <= 0.0) {
            self.state = if self.aborting { RunState::Aborted } else { RunState::Paused { halted: None } };
            self.stop_at = None;
            self.direction = 1.0;
            self.pausing = false;
            self.rate = 0.0;
        }
        acts
    }

    /// Abort the run: at rest it ends now (true); while its clock runs it
    /// slows to rest like a pause, and ends there (`advance` ends it).
    pub fn abort(&mut self) -> bool {
        self.stop_at = None;
        if self.state == RunState::Running && self.rate > 0.0 {
            self.pausing = true;
            self.aborting = true;
            false
        } else {
            self.state = RunState::Aborted;
            true
        }
    }

    /// The first waypoint ahead at which the clock, slowing at `clock_accel`
    /// from its rate now, can come to rest; `None` running backwards or past
    /// the last.
    pub fn next_stop(&self, clock_accel: f64) -> Option<f64> {
        if self.direction < 0.0 {
            return None;
        }
        // A tick's worth more than the braking distance.
        let braking = self.rate * self.rate / (2.0 * clock_accel) * 1.05 + self.rate * 0.01;
        self.waypoint_times().find(|&t| t > self.clock + braking + 1e-9)
    }

    /// Start (or resume) from rest.
    pub fn start(&mut self) {
        self.state = RunState::Running;
        self.pausing = false;
        self.rate = 0.0;
    }

    /// Note where the moving arm's measured tip is against the plan now.
    pub fn track(&mut self, profile: &Profile, arm: usize, measured: &ArmShape) {
        let Some(place) = self.place(profile, self.clock) else { return };
        if place.arm != arm {
            return;
        }
        let Some(profile_arm) = profile.arms.get(arm) else { return };
        let tip = tool_pose(profile_arm, measured).translation.vector;
        let error = (tip - place.target.position).norm();
        let t = &mut self.tracking;
        t.count += 1;
        t.sum += error;
        t.max = t.max.max(error);
        t.last = error;
    }
}
