//! The sequence file (TOML): settings, then `[[stages]]` in order. Every value
//! that can be refused keeps its span, so that the refusal names its line.

use super::{
    Act, DEFAULT_CUT_TOLERANCE, DEFAULT_TOLERANCE, Motion, Sequence, SequenceError, Stage, StageKind, Waypoint, unit,
};
use crate::math::Vec3;
use crate::profile::line_column;
use serde::Deserialize;
use toml::Spanned;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSequence {
    name: String,
    #[serde(default)]
    #[allow(dead_code)] // for the reader of the file
    description: String,
    tool_axis: Option<Spanned<Vec<f64>>>,
    cut_depth_mm: Option<Spanned<f64>>,
    cut_tolerance_mm: Option<Spanned<f64>>,
    tolerance_mm: Option<Spanned<f64>>,
    stages: Spanned<Vec<Spanned<RawStage>>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStage {
    kind: Spanned<String>,
    arm: Option<Spanned<String>>,
    feed_mm_s: Option<Spanned<f64>>,
    #[serde(default)]
    waypoints: Vec<Spanned<Vec<f64>>>,
    #[serde(default)]
    home: bool,
    rpm: Option<Spanned<f64>>,
    seconds: Option<Spanned<f64>>,
}

const KINDS: &str = "approach, cut, exit, return, move, gripper_open, gripper_close, spindle_on, spindle_off or dwell";

struct Reader<'a> {
    text: &'a str,
    source: &'a str,
    problems: Vec<String>,
}

impl Reader<'_> {
    fn line(&self, span: std::ops::Range<usize>) -> usize {
        line_column(self.text, span.start).0
    }

    fn refuse(&mut self, span: std::ops::Range<usize>, field: &str, what: &str) {
        let (line, column) = line_column(self.text, span.start);
        self.problems.push(format!("{}:{line}:{column}: {field}: {what}", self.source));
    }

    /// A positive, finite number, or a refusal.
    fn positive(&mut self, value: &Spanned<f64>, field: &str, unit: &str) -> f64 {
        let v = *value.get_ref();
        if !(v.is_finite() && v > 0.0) {
            self.refuse(value.span(), field, &format!("{v} {unit} must be a number above 0"));
        }
        v
    }

    fn direction(&mut self, value: &Spanned<Vec<f64>>, field: &str) -> Option<Vec3> {
        let v = value.get_ref();
        let found = (v.len() == 3).then(|| Vec3::new(v[0], v[1], v[2])).and_then(unit);
        if found.is_none() {
            self.refuse(value.span(), field, "write a direction as [x, y, z], not all zero");
        }
        found
    }
}

pub(super) fn read(text: &str, source: &str) -> Result<Sequence, SequenceError> {
    let raw: RawSequence = toml::from_str(text).map_err(|e| {
        let (line, column) = e.span().map(|s| line_column(text, s.start)).unwrap_or((0, 0));
        SequenceError::Invalid { problems: vec![format!("{source}:{line}:{column}: {}", e.message().trim())] }
    })?;
    let mut r = Reader { text, source, problems: Vec::new() };
    let tool_axis = raw.tool_axis.as_ref().and_then(|a| r.direction(a, "tool_axis"));
    let cut_depth = raw.cut_depth_mm.as_ref().map_or(0.0, |d| {
        let v = *d.get_ref();
        if !(v.is_finite() && v >= 0.0) {
            r.refuse(d.span(), "cut_depth_mm", "must be 0 or more");
        }
        v
    });
    let cut_tolerance =
        raw.cut_tolerance_mm.as_ref().map_or(DEFAULT_CUT_TOLERANCE, |t| r.positive(t, "cut_tolerance_mm", "mm"));
    let tolerance = raw.tolerance_mm.as_ref().map_or(DEFAULT_TOLERANCE, |t| r.positive(t, "tolerance_mm", "mm"));
    let mut stages = Vec::new();
    if raw.stages.get_ref().is_empty() {
        r.refuse(raw.stages.span(), "stages", "a sequence needs at least one [[stages]] entry");
    }
    for (i, stage) in raw.stages.get_ref().iter().enumerate() {
        if let Some(s) = read_stage(&mut r, stage, i + 1) {
            stages.push(s);
        }
    }
    if !r.problems.is_empty() {
        return Err(SequenceError::Invalid { problems: r.problems });
    }
    Ok(Sequence { name: raw.name, source: source.to_string(), tool_axis, cut_depth, cut_tolerance, tolerance, stages })
}

fn read_stage(r: &mut Reader, raw: &Spanned<RawStage>, number: usize) -> Option<Stage> {
    let s = raw.get_ref();
    let line = r.line(raw.span());
    let field = |name: &str| format!("stage {number} / {name}");
    let kind = s.kind.get_ref().as_str();
    let motion = match kind {
        "approach" => Some(Motion::Approach),
        "cut" => Some(Motion::Cut),
        "exit" => Some(Motion::Exit),
        "return" => Some(Motion::Return),
        "move" => Some(Motion::Move),
        _ => None,
    };
    // Fields that belong to the other kind of stage are refused, not ignored.
    let stray = |r: &mut Reader, present: bool, span: Option<std::ops::Range<usize>>, name: &str| {
        if present {
            r.refuse(span.unwrap_or(raw.span()), &field(name), &format!("a {kind} stage has no {name}; remove it"));
        }
    };
    if let Some(motion) = motion {
        stray(r, s.rpm.is_some(), s.rpm.as_ref().map(Spanned::span), "rpm");
        stray(r, s.seconds.is_some(), s.seconds.as_ref().map(Spanned::span), "seconds");
        let Some(arm) = &s.arm else {
            r.refuse(raw.span(), &field("arm"), "a motion stage needs `arm = \"left\"` or another arm of the profile");
            return None;
        };
        let Some(feed) = &s.feed_mm_s else {
            r.refuse(raw.span(), &field("feed_mm_s"), "a motion stage needs its feed, mm/s");
            return None;
        };
        let feed = r.positive(feed, &field("feed_mm_s"), "mm/s");
        let mut waypoints = Vec::new();
        for (k, w) in s.waypoints.iter().enumerate() {
            let v = w.get_ref();
            let name = field(&format!("waypoints[{}]", k + 1));
            if !(v.len() == 3 || v.len() == 6) || !v.iter().all(|x| x.is_finite()) {
                r.refuse(
                    w.span(),
                    &name,
                    "write a waypoint as [x, y, z] mm or [x, y, z, ax, ay, az] with the tool axis",
                );
                continue;
            }
            let axis = if v.len() == 6 {
                let a = unit(Vec3::new(v[3], v[4], v[5]));
                if a.is_none() {
                    r.refuse(w.span(), &name, "its tool axis is zero; give a direction or leave it out");
                }
                a
            } else {
                None
            };
            waypoints.push(Waypoint { position: Vec3::new(v[0], v[1], v[2]), axis, line: r.line(w.span()) });
        }
        if waypoints.is_empty() && !s.home {
            r.refuse(raw.span(), &field("waypoints"), "a motion stage needs waypoints, or `home = true`");
        }
        return Some(Stage {
            kind: StageKind::Motion { motion, arm: arm.get_ref().clone(), feed, waypoints, home: s.home },
            line,
        });
    }
    stray(r, s.arm.is_some(), s.arm.as_ref().map(Spanned::span), "arm");
    stray(r, s.feed_mm_s.is_some(), s.feed_mm_s.as_ref().map(Spanned::span), "feed_mm_s");
    stray(r, !s.waypoints.is_empty(), s.waypoints.first().map(Spanned::span), "waypoints");
    stray(r, s.home, None, "home");
    let act = match kind {
        "gripper_open" => Act::GripperOpen,
        "gripper_close" => Act::GripperClose,
        "spindle_off" => Act::SpindleOff,
        "spindle_on" => {
            let Some(rpm) = &s.rpm else {
                r.refuse(raw.span(), &field("rpm"), "spindle_on needs its speed: `rpm = 8000`");
                return None;
            };
            Act::SpindleOn { rpm: r.positive(rpm, &field("rpm"), "rpm") }
        }
        "dwell" => {
            let Some(seconds) = &s.seconds else {
                r.refuse(raw.span(), &field("seconds"), "dwell needs its time: `seconds = 1.5`");
                return None;
            };
            Act::Dwell { seconds: r.positive(seconds, &field("seconds"), "s") }
        }
        other => {
            r.refuse(s.kind.span(), &field("kind"), &format!("unknown kind \"{other}\"; use {KINDS}"));
            return None;
        }
    };
    if !matches!(act, Act::SpindleOn { .. }) {
        stray(r, s.rpm.is_some(), s.rpm.as_ref().map(Spanned::span), "rpm");
    }
    if !matches!(act, Act::Dwell { .. }) {
        stray(r, s.seconds.is_some(), s.seconds.as_ref().map(Spanned::span), "seconds");
    }
    Some(Stage { kind: StageKind::Action(act), line })
}
