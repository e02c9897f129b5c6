//! What a recording says happened: the planned against the measured tip path
//! of each arm, stage by stage (measured through the forward kinematics of the
//! measured cable lengths), following errors per motor, the link, and every
//! fault and refusal with its time.

pub mod plot;
pub mod series;
mod telemetry;

use super::chunks::{Decoded, map_chunks};
use super::read::{ReadError, parse};
use super::{Record, topic};
use crate::cables::{CableLengths, shape_from_lengths, straight_lengths};
use crate::console::said::Severity;
use crate::kinematics::tool_pose;
use crate::link::protocol::MOTORS;
use crate::math::Vec3;
use crate::motors::arm_motors;
use crate::profile::Profile;
use crate::shape::ArmShape;
use serde::Serialize;
use series::{LinkSample, Sample, Series, StageSeries};
use std::path::Path;
use telemetry::TelemetryUsed;

#[derive(Debug, Clone, Serialize, Default, PartialEq)]
pub struct StageError {
    pub stage: usize,
    pub name: String,
    pub arm: String,
    pub samples: usize,
    pub mean_mm: f64,
    pub max_mm: f64,
}

#[derive(Debug, Clone, Serialize, Default, PartialEq)]
pub struct MotorFollowing {
    pub motor: usize,
    pub samples: usize,
    /// Largest and RMS |commanded - measured| while the pack was armed, counts.
    pub max_counts: i64,
    pub rms_counts: f64,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Event {
    /// Seconds from the start of the recording.
    pub time_s: f64,
    pub what: String,
}

#[derive(Debug, Clone, Serialize, Default, PartialEq)]
pub struct LinkSummary {
    pub sent: u64,
    pub received: u64,
    pub lost: u64,
    pub stale: u64,
    pub sessions: u64,
    pub errors: u64,
    pub round_trip_ms: Option<f64>,
    pub losses: Vec<Event>,
}

/// One run of a loaded sequence: from its start to its end, or to the end of
/// the recording.
#[derive(Debug, Clone, Serialize, Default, PartialEq)]
pub struct RunReport {
    /// 1 for the session's first run.
    pub run: usize,
    pub sequence: String,
    pub path: String,
    /// Seconds from the start of the recording.
    pub start_s: f64,
    pub end_s: f64,
    /// `finished`, `aborted`, `halted`, `paused` or `running` (when the
    /// recording ends on it).
    pub outcome: String,
    /// Why, in words: who aborted it, what halted it.
    pub why: String,
    /// Every halt on the way (a halted run may be resumed), with its reason.
    pub halts: Vec<Event>,
    /// Planned against measured tip, per stage the run reached.
    pub stages: Vec<StageError>,
}

#[derive(Debug, Clone, Serialize, Default, PartialEq)]
pub struct Report {
    pub file: String,
    pub version: String,
    pub link: String,
    pub duration_s: f64,
    pub truncated: bool,
    pub setpoints: u64,
    pub telemetry: u64,
    pub actions: u64,
    pub sequences: Vec<String>,
    /// Each run of a sequence, with its outcome and its stages.
    pub runs: Vec<RunReport>,
    pub following: Vec<MotorFollowing>,
    pub link_stats: LinkSummary,
    pub faults: Vec<Event>,
    pub refusals: Vec<Event>,
    /// The figures `--plot` wrote, and those it could not draw.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub figures: Option<plot::Figures>,
}

/// Per-stage sums while they accumulate.
#[derive(Default)]
struct Accumulator {
    samples: usize,
    sum: f64,
    max: f64,
    path: Vec<Sample>,
}

/// A run while it is read: its report so far, its last state, its stages' sums.
struct OpenRun {
    report: RunReport,
    state: String,
    halted: Option<String>,
    stages: Vec<((usize, usize), Accumulator)>,
    /// Its plan's points, for the figures.
    points: std::sync::Arc<Vec<[f64; 6]>>,
}

/// The plan runs follow, while the next is loaded.
#[derive(Default)]
struct Loaded {
    name: String,
    path: String,
    stages: Vec<String>,
    points: std::sync::Arc<Vec<[f64; 6]>>,
}

/// A run's outcome from its last state: (outcome, why).
fn outcome(state: &str, halted: Option<&str>) -> (&'static str, String) {
    match state {
        "FINISHED" => ("finished", "every stage done".into()),
        "ABORTED" => ("aborted", "aborted by the operator".into()),
        "HALTED" => ("halted", halted.map_or("halted (the recording does not say why)".into(), |w| w.to_string())),
        "PAUSED" => ("paused", "paused by the operator, and not resumed".into()),
        _ => ("running", "still running when the recording ends (the console was stopped or killed)".into()),
    }
}

/// What a worker makes of one chunk: its setpoints counted, and the
/// records the report reads, parsed (telemetry only for what it uses).
#[derive(Default)]
struct Parsed {
    setpoints: u64,
    records: Vec<(u64, Item)>,
}

enum Item {
    Telemetry(TelemetryUsed),
    Other(Record),
}

/// Parse what the report reads of one chunk. Setpoints are only counted and
/// other channels (the live view's scenes among them) passed over unread.
fn parse_chunk(chunk: &Decoded) -> Parsed {
    let mut parsed = Parsed::default();
    for (topic, time, data) in chunk.messages() {
        let item = match topic {
            topic::SETPOINT => {
                parsed.setpoints += 1;
                continue;
            }
            topic::TELEMETRY => match telemetry::parse(data) {
                Some(t) => Item::Telemetry(t),
                None => continue,
            },
            _ if topic::ALL.contains(&topic) => match parse(topic, data) {
                Some(r) => Item::Other(r),
                None => continue,
            },
            _ => continue,
        };
        parsed.records.push((time, item));
    }
    parsed
}

/// Threads that decompress and parse chunks (the telemetry's JSON is most of
/// the cost); this one adds up, in file order.
fn workers() -> usize {
    std::thread::available_parallelism().map_or(2, |n| n.get()).clamp(1, 4)
}

/// Read the recording at `path` and report on it.
pub fn report(path: &Path) -> Result<Report, ReadError> {
    report_with_series(path).map(|(r, _)| r)
}

/// The report, and the series over time its figures draw.
pub fn report_with_series(path: &Path) -> Result<(Report, Series), ReadError> {
    let mut r = Report { file: path.display().to_string(), ..Report::default() };
    let mut fold = Fold::default();
    let truncated = map_chunks(path, workers(), crate::viewer::topic::is_view, parse_chunk, |parsed| {
        r.setpoints += parsed.setpoints;
        for (time, item) in parsed.records {
            fold.record(&mut r, time, item);
        }
    })?;
    r.truncated = truncated;
    Ok(fold.finish(r))
}

/// The report while the records are added up, in file order.
#[derive(Default)]
struct Fold {
    profile: Option<Profile>,
    start: Option<u64>,
    last_time: u64,
    latest_positions: Option<Vec<i32>>,
    fits: Vec<Option<ArmShape>>,
    loaded: Loaded,
    open: Option<OpenRun>,
    runs: Vec<(OpenRun, Vec<String>)>,
    following: Vec<(usize, i64, f64)>,
    was_fault: bool,
    series: Series,
}

impl Fold {
    fn record(&mut self, r: &mut Report, time: u64, item: Item) {
        let t0 = *self.start.get_or_insert(time);
        self.last_time = self.last_time.max(time);
        let at = (time.saturating_sub(t0)) as f64 * 1e-9;
        let record = match item {
            Item::Telemetry(t) => return self.telemetry(r, at, t),
            Item::Other(record) => record,
        };
        match record {
            Record::Session(s) => {
                r.version = s.version;
                r.link = s.link;
                self.profile = Profile::from_toml(&s.profile_toml, &s.profile_source).ok();
            }
            Record::Action(_) => r.actions += 1,
            Record::Log(l) => {
                let text = l.text;
                if let Some(run) = &mut self.open {
                    run.log(at, &text);
                }
                // As the console said it; a recording older than that, from its words.
                let severity = l.severity.unwrap_or_else(|| Severity::of_old_words(&text));
                if severity == Severity::Warning {
                    r.refusals.push(Event { time_s: at, what: text });
                } else if text.starts_with("the pack reports a fault") {
                    // Already listed, with its motors, from the telemetry.
                } else if severity == Severity::Fault {
                    r.faults.push(Event { time_s: at, what: text });
                }
            }
            Record::Link(l) => {
                if l.event == "lost" {
                    r.link_stats.losses.push(Event { time_s: at, what: "link lost".into() });
                } else if l.event == "back" {
                    r.link_stats.losses.push(Event { time_s: at, what: "link back".into() });
                }
                self.series.link.push(LinkSample {
                    time_s: at,
                    event: l.event.clone(),
                    sent: l.sent,
                    lost: l.lost,
                    round_trip_ms: l.round_trip_ms,
                });
                r.link_stats.sent = l.sent;
                r.link_stats.received = l.received;
                r.link_stats.lost = l.lost;
                r.link_stats.stale = l.stale;
                r.link_stats.sessions = l.sessions;
                r.link_stats.errors = l.errors.values().sum();
                r.link_stats.round_trip_ms = l.round_trip_ms;
            }
            Record::Plan(p) => {
                r.sequences.push(format!(
                    "{} ({}){}",
                    p.name,
                    p.path,
                    if p.passed { "" } else { ": preflight FAILED" }
                ));
                // A new plan ends the run of the last one, as it stood.
                if let Some(run) = self.open.take() {
                    self.runs.push((run, std::mem::take(&mut self.loaded.stages)));
                }
                self.loaded =
                    Loaded { name: p.name, path: p.path, stages: p.stages, points: std::sync::Arc::new(p.points) };
            }
            Record::Run(run) => self.run(at, &run),
            Record::Setpoint(_) | Record::Telemetry(_) | Record::View(_) => {}
        }
    }

    fn telemetry(&mut self, r: &mut Report, at: f64, t: TelemetryUsed) {
        r.telemetry += 1;
        let fault = t.state == "Fault";
        if fault && !self.was_fault {
            let motors: Vec<String> = t
                .errors
                .iter()
                .enumerate()
                .filter(|(_, e)| **e & crate::link::protocol::errors::FAULTS != 0)
                .map(|(i, e)| format!("motor {} {}", i + 1, crate::console::view::error_names(*e)))
                .collect();
            r.faults.push(Event { time_s: at, what: format!("pack in fault: {}", motors.join(", ")) });
        }
        self.was_fault = fault;
        if t.state == "Armed" {
            if self.following.is_empty() {
                self.following = vec![(0usize, 0i64, 0.0f64); MOTORS];
            }
            let mut errors = [None; MOTORS];
            for (m, f) in self.following.iter_mut().enumerate() {
                if let (Some(&c), Some(&p)) = (t.commanded.get(m), t.position.get(m)) {
                    let e = (i64::from(c) - i64::from(p)).abs();
                    f.0 += 1;
                    f.1 = f.1.max(e);
                    f.2 += (e * e) as f64;
                    errors[m] = Some(e);
                }
            }
            self.series.following.add(at, &errors);
        }
        self.latest_positions = Some(t.position);
    }

    fn run(&mut self, at: f64, run: &super::RunRecord) {
        let ended = self.open.as_ref().is_some_and(|o| matches!(o.state.as_str(), "FINISHED" | "ABORTED"));
        if ended && let Some(o) = self.open.take() {
            self.runs.push((o, self.loaded.stages.clone()));
        }
        if self.open.is_none() {
            // A run starts when its clock first runs.
            if run.state != "RUNNING" {
                return;
            }
            self.open = Some(OpenRun {
                report: RunReport {
                    run: self.runs.len() + 1,
                    sequence: self.loaded.name.clone(),
                    path: self.loaded.path.clone(),
                    start_s: at,
                    ..RunReport::default()
                },
                state: String::new(),
                halted: None,
                stages: Vec::new(),
                points: self.loaded.points.clone(),
            });
        }
        let Some(o) = &mut self.open else { return };
        o.report.end_s = at;
        if run.state == "HALTED" && o.state != "HALTED" {
            let why = run.halted.clone().or_else(|| o.halted.clone());
            o.report.halts.push(Event {
                time_s: at,
                what: why.clone().unwrap_or_else(|| "halted (the recording does not say why)".into()),
            });
            o.halted = why;
        } else if run.halted.is_some() {
            o.halted.clone_from(&run.halted);
        }
        o.state = run.state.clone();
        if run.state != "RUNNING" {
            return;
        }
        let (Some(profile), Some(positions)) = (&self.profile, &self.latest_positions) else { return };
        let Some(tip) = measured_tip(profile, run.arm, positions, &mut self.fits) else { return };
        let planned = Vec3::new(run.planned_mm[0], run.planned_mm[1], run.planned_mm[2]);
        let error = (tip - planned).norm();
        let key = (run.stage, run.arm);
        if o.stages.last().is_none_or(|(k, _)| *k != key) {
            o.stages.push((key, Accumulator::default()));
        }
        if let Some((_, a)) = o.stages.last_mut() {
            a.samples += 1;
            a.sum += error;
            a.max = a.max.max(error);
            a.path.push(Sample { time_s: at, tip: tip.into(), planned: run.planned_mm, error_mm: error });
        }
    }

    fn finish(mut self, mut r: Report) -> (Report, Series) {
        r.duration_s = self.start.map_or(0.0, |s| self.last_time.saturating_sub(s) as f64 * 1e-9);
        let profile = &self.profile;
        let arm_name =
            |i: usize| profile.as_ref().and_then(|p| p.arms.get(i)).map_or(format!("arm {i}"), |a| a.name.clone());
        if let Some(run) = self.open.take() {
            self.runs.push((run, self.loaded.stages));
        }
        let mut series = self.series;
        for (run, names) in self.runs {
            let (report, stages) = run.finish(&names, &arm_name);
            r.runs.push(report);
            series.runs.push(stages);
        }
        if self.following.is_empty() {
            self.following = vec![(0usize, 0i64, 0.0f64); MOTORS];
        }
        r.following = self
            .following
            .into_iter()
            .enumerate()
            .map(|(m, (n, max, sq))| MotorFollowing {
                motor: m + 1,
                samples: n,
                max_counts: max,
                rms_counts: if n > 0 { (sq / n as f64).sqrt() } else { 0.0 },
            })
            .collect();
        series.duration_s = r.duration_s;
        series.gripper_motor = profile.as_ref().and_then(|p| p.gripper.as_ref()).map(|g| usize::from(g.motor));
        (r, series)
    }
}

impl OpenRun {
    /// A message said during the run: what halted it, for recordings whose
    /// run records do not say; how it ended, when its last record came too late.
    fn log(&mut self, at: f64, text: &str) {
        if let Some(rest) = text.strip_prefix("sequence halted at stage ") {
            let why = rest.split_once(": ").map_or(rest, |(_, w)| w);
            let why = why.split_once("; resuming").map_or(why, |(w, _)| w);
            self.halted = Some(why.to_string());
        } else if text.starts_with("sequence aborted") {
            self.state = "ABORTED".into();
            self.report.end_s = at;
        } else if text == "sequence finished" {
            self.state = "FINISHED".into();
            self.report.end_s = at;
        }
    }

    /// The run's report, its stages named from its plan's `names`, and the
    /// paths of its stages for the figures.
    fn finish(self, names: &[String], arm_name: &impl Fn(usize) -> String) -> (RunReport, Vec<StageSeries>) {
        let (outcome, why) = outcome(&self.state, self.halted.as_deref());
        let mut report = self.report;
        report.outcome = outcome.into();
        report.why = why;
        let mut paths = Vec::new();
        for ((stage, arm), a) in self.stages {
            report.stages.push(StageError {
                stage: stage + 1,
                name: names.get(stage).cloned().unwrap_or_default(),
                arm: arm_name(arm),
                samples: a.samples,
                mean_mm: if a.samples > 0 { a.sum / a.samples as f64 } else { 0.0 },
                max_mm: a.max,
            });
            // The plan's points of this stage and arm (time_s, arm, stage, x, y, z).
            let planned = self
                .points
                .iter()
                .filter(|p| p[2] == stage as f64 && p[1] == arm as f64)
                .map(|p| [p[3], p[4], p[5]])
                .collect();
            paths.push(StageSeries { planned, measured: a.path });
        }
        (report, paths)
    }
}

/// The tool point of arm `arm` from the measured motor positions: the shape
/// fitted to its cable lengths (warm-started from the last fit), through the
/// forward kinematics.
fn measured_tip(profile: &Profile, arm: usize, positions: &[i32], fits: &mut Vec<Option<ArmShape>>) -> Option<Vec3> {
    let a = profile.arms.get(arm)?;
    let motors = arm_motors(profile, a)?;
    let straight = straight_lengths(a);
    let mut lengths = CableLengths::zeros();
    for (c, m) in motors.iter().enumerate() {
        let p = *positions.get(usize::from(m.id) - 1)?;
        lengths[c] = straight[c] + m.change_mm(i64::from(p));
    }
    if fits.len() < profile.arms.len() {
        fits.resize(profile.arms.len(), None);
    }
    let guess = fits[arm].unwrap_or(a.home);
    let (shape, _) = shape_from_lengths(a, &lengths, &guess);
    fits[arm] = Some(shape);
    Some(tool_pose(a, &shape).translation.vector)
}

impl Report {
    /// The report in words.
    pub fn text(&self) -> String {
        let mut s = format!("recording {} (tendon {}, link {})\n", self.file, self.version, self.link);
        s += &format!(
            "  {:.1} s, {} setpoints, {} telemetry frames, {} operator actions{}\n",
            self.duration_s,
            self.setpoints,
            self.telemetry,
            self.actions,
            if self.truncated {
                "; the file ends mid-chunk (the console did not close it): read to its last complete chunk"
            } else {
                ""
            }
        );
        for q in &self.sequences {
            s += &format!("  sequence: {q}\n");
        }
        for run in &self.runs {
            s += &format!(
                "  run {} of {} ({}): {:.1} s to {:.1} s, {}: {}\n",
                run.run,
                run.sequence,
                run.path,
                run.start_s,
                run.end_s,
                run.outcome.to_uppercase(),
                run.why
            );
            for h in &run.halts {
                s += &format!("    {:8.2} s  halted: {}\n", h.time_s, h.what);
            }
            if run.stages.is_empty() {
                s += "    no stage reached with the arm measured\n";
            } else {
                s += "    planned against measured tip (the reference prototype: 2.5 mm mean):\n";
            }
            for st in &run.stages {
                s += &format!(
                    "    stage {:2} {:<24} {:>5} arm: mean {:.3} mm, max {:.3} mm over {} samples\n",
                    st.stage, st.name, st.arm, st.mean_mm, st.max_mm, st.samples
                );
            }
        }
        let worst: Vec<String> = {
            let mut f: Vec<&MotorFollowing> = self.following.iter().filter(|f| f.samples > 0).collect();
            f.sort_by_key(|f| std::cmp::Reverse(f.max_counts));
            f.iter()
                .take(5)
                .map(|f| format!("motor {} max {} rms {:.1}", f.motor, f.max_counts, f.rms_counts))
                .collect()
        };
        if !worst.is_empty() {
            s += &format!("  following error while armed, counts (largest first): {}\n", worst.join("; "));
        }
        let l = &self.link_stats;
        s += &format!(
            "  link: {} sent, {} received, {} lost, {} stale, {} sessions, {} refused, round trip {}\n",
            l.sent,
            l.received,
            l.lost,
            l.stale,
            l.sessions,
            l.errors,
            l.round_trip_ms.map_or("-".to_string(), |m| format!("{m:.2} ms"))
        );
        for e in &l.losses {
            s += &format!("    {:8.2} s  {}\n", e.time_s, e.what);
        }
        for (title, events) in [("faults and stops", &self.faults), ("refusals", &self.refusals)] {
            s += &format!("  {title}: {}\n", events.len());
            for e in events {
                s += &format!("    {:8.2} s  {}\n", e.time_s, e.what);
            }
        }
        if let Some(figures) = &self.figures {
            s += &format!("  figures: {} written\n", figures.written.len());
            for f in &figures.written {
                s += &format!("    {}  {}\n", f.file, f.what);
            }
            for n in &figures.not_drawn {
                s += &format!("    not drawn: {}: {}\n", n.what, n.why);
            }
        }
        s
    }
}
