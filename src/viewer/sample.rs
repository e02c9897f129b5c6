//! What the view is drawn from: a few numbers copied from the console as it
//! stands, cheap enough for the stream's thread to take 30 times a second.
//! Everything that costs (fitting shapes, building and encoding the scene) is
//! done from it on the viewer's own thread.

use crate::console::state::Console;
use crate::ik::Target;
use crate::link::protocol::MOTORS;
use crate::math::Vec3;
use crate::path::Plan;
use crate::record::PlanRecord;
use crate::shape::ArmShape;
use std::sync::Arc;

/// The loaded plan, as the console has it (live) or as it was recorded (replay).
#[derive(Debug, Clone)]
pub enum PlanSource {
    Live(Arc<Plan>),
    Recorded(Arc<PlanRecord>),
}

impl PlanSource {
    /// Which plan this is: the same plan is drawn once, not at every sample.
    pub fn identity(&self) -> usize {
        match self {
            PlanSource::Live(p) => Arc::as_ptr(p) as usize,
            PlanSource::Recorded(p) => Arc::as_ptr(p) as usize,
        }
    }

    /// Every planned point: (arm, stage, tool point, mm).
    pub fn points(&self) -> Vec<(usize, usize, Vec3)> {
        match self {
            PlanSource::Live(p) => p.points.iter().map(|q| (q.arm, q.stage, q.target)).collect(),
            PlanSource::Recorded(p) => p
                .points
                .iter()
                .filter(|q| q.iter().all(|v| v.is_finite()) && q[1] >= 0.0 && q[2] >= 0.0)
                // A recorded index is a small whole number; one that is not
                // (a damaged file) is drawn with arm or stage 0's.
                .map(|q| (q[1] as usize, q[2] as usize, Vec3::new(q[3], q[4], q[5])))
                .collect(),
        }
    }
}

/// One arm as the console has it.
#[derive(Debug, Clone, Copy)]
pub struct ArmSample {
    /// Where the arm is being sent: the shape its cables are being driven
    /// towards (a start for fitting the commanded cables).
    pub goal: ArmShape,
    /// The shape the measured cables say it has.
    pub measured: Option<ArmShape>,
    /// The pose the operator's jogs aim at.
    pub target: Target,
}

/// The console at one moment, for the view.
#[derive(Debug, Clone)]
pub struct ViewSample {
    /// When, ns since the UNIX epoch (a replay: when it was recorded).
    pub time_ns: u64,
    pub arms: Vec<ArmSample>,
    /// Motor positions commanded, and measured (from the latest telemetry), counts.
    pub commanded: [i32; MOTORS],
    pub measured: Option<[i32; MOTORS]>,
    pub pack_state: Option<String>,
    pub armed: bool,
    pub spindle_rpm: f64,
    pub spindle_measured_rpm: Option<f64>,
    pub round_trip_ms: Option<f64>,
    pub sent: u64,
    pub received: u64,
    pub lost: u64,
    pub plan: Option<PlanSource>,
    /// Where the run's plan is now: (arm, tool point, mm).
    pub planned: Option<(usize, Vec3)>,
    /// Messages said so far, and those said after the `since` the sample was
    /// taken with: (console time, s; text).
    pub said: u64,
    pub messages: Vec<(f64, String)>,
}

impl ViewSample {
    /// The console as it stands, with the messages said after the first `since`.
    pub fn of(console: &Console, time_ns: u64, since: u64) -> ViewSample {
        let arms = console
            .arms
            .iter()
            .map(|a| ArmSample { goal: a.shape, measured: a.measured.map(|(s, _)| s), target: a.target })
            .collect();
        let new = usize::try_from(console.said.saturating_sub(since)).unwrap_or(usize::MAX).min(console.log.len());
        let messages = console.log.iter().skip(console.log.len() - new).cloned().collect();
        let stats = &console.link.stats;
        let (plan, planned) = match (&console.sequence, &console.replay) {
            (Some(run), _) => (
                Some(PlanSource::Live(run.plan.clone())),
                run.place(&console.profile, run.clock).map(|p| (p.arm, p.target.position)),
            ),
            (None, Some(replay)) => (
                replay.plan.clone().map(PlanSource::Recorded),
                replay.run.as_ref().map(|r| (r.arm, Vec3::new(r.planned_mm[0], r.planned_mm[1], r.planned_mm[2]))),
            ),
            (None, None) => (None, None),
        };
        ViewSample {
            time_ns,
            arms,
            commanded: console.commanded,
            measured: console.pack.as_ref().map(|t| std::array::from_fn(|m| t.motors[m].position)),
            pack_state: console.pack.as_ref().map(|t| format!("{:?}", t.state)),
            armed: console.armed(),
            spindle_rpm: console.spindle_rpm,
            spindle_measured_rpm: console.pack.as_ref().map(|t| f64::from(t.spindle_rpm)),
            round_trip_ms: stats.round_trip_mean.map(|s| s * 1e3),
            sent: stats.sent,
            received: stats.received,
            lost: stats.lost,
            plan,
            planned,
            said: console.said,
            messages,
        }
    }
}
