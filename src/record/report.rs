//! What a recording says happened: the planned against the measured tip path
//! of each arm, stage by stage (measured through the forward kinematics of the
//! measured cable lengths), following errors per motor, the link, and every
//! fault and refusal with its time.

use super::read::{ReadError, parse, stream_raw};
use super::{Record, topic};
use crate::cables::{CableLengths, shape_from_lengths, straight_lengths};
use crate::kinematics::tool_pose;
use crate::link::protocol::MOTORS;
use crate::math::Vec3;
use crate::motors::arm_motors;
use crate::profile::Profile;
use crate::shape::ArmShape;
use serde::Serialize;
use std::path::Path;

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
    /// Planned against measured tip, per stage run.
    pub stages: Vec<StageError>,
    pub following: Vec<MotorFollowing>,
    pub link_stats: LinkSummary,
    pub faults: Vec<Event>,
    pub refusals: Vec<Event>,
}

/// The part of a telemetry record the report reads (the rest is skipped unparsed).
#[derive(serde::Deserialize)]
struct TelemetryUsed {
    state: String,
    position: Vec<i32>,
    commanded: Vec<i32>,
    errors: Vec<u16>,
}

/// Per-stage sums while they accumulate.
#[derive(Default)]
struct Accumulator {
    samples: usize,
    sum: f64,
    max: f64,
}

/// Read the recording at `path` and report on it.
pub fn report(path: &Path) -> Result<Report, ReadError> {
    let mut r = Report { file: path.display().to_string(), ..Report::default() };
    let mut profile: Option<Profile> = None;
    let mut start: Option<u64> = None;
    let mut last_time = 0u64;
    let mut latest_positions: Option<Vec<i32>> = None;
    let mut fits: Vec<Option<ArmShape>> = Vec::new();
    let mut stage_names: Vec<String> = Vec::new();
    let mut stages: Vec<((usize, usize), Accumulator)> = Vec::new();
    let mut following = vec![(0usize, 0i64, 0.0f64); MOTORS];
    let mut was_fault = false;
    let mut setpoints = 0u64;
    // Two threads: one reads and decompresses the file, this one parses and
    // adds up, a batch of messages at a time.
    let (tx, rx) = std::sync::mpsc::sync_channel::<Vec<(&'static str, u64, Vec<u8>)>>(8);
    let reader = std::thread::spawn({
        let path = path.to_path_buf();
        move || {
            let mut batch = Vec::with_capacity(4096);
            let truncated = stream_raw(&path, |topic, time, data| {
                let Some(&topic) = topic::ALL.iter().find(|t| **t == topic) else { return };
                // Setpoints are only counted: their bytes need not travel.
                let data = if topic == topic::SETPOINT { Vec::new() } else { data.to_vec() };
                batch.push((topic, time, data));
                if batch.len() == batch.capacity() {
                    let _ = tx.send(std::mem::replace(&mut batch, Vec::with_capacity(4096)));
                }
            });
            let _ = tx.send(batch);
            truncated
        }
    });
    let mut each = |topic: &str, time: u64, data: &[u8]| {
        // Setpoints are only counted, and telemetry parsed for what the report
        // uses: they are nearly all of a long file.
        let record = match topic {
            topic::SETPOINT => {
                setpoints += 1;
                return;
            }
            topic::TELEMETRY => match serde_json::from_slice::<TelemetryUsed>(data) {
                Ok(t) => Record::Telemetry(super::TelemetryRecord {
                    state: t.state,
                    position: t.position,
                    commanded: t.commanded,
                    errors: t.errors,
                    ..super::TelemetryRecord::default()
                }),
                Err(_) => return,
            },
            _ => match parse(topic, data) {
                Some(r) => r,
                None => return,
            },
        };
        {
            let t0 = *start.get_or_insert(time);
            last_time = last_time.max(time);
            let at = (time.saturating_sub(t0)) as f64 * 1e-9;
            match record {
                Record::Session(s) => {
                    r.version = s.version;
                    r.link = s.link;
                    profile = Profile::from_toml(&s.profile_toml, &s.profile_source).ok();
                }
                Record::Telemetry(t) => {
                    r.telemetry += 1;
                    let fault = t.state == "Fault";
                    if fault && !was_fault {
                        let motors: Vec<String> = t
                            .errors
                            .iter()
                            .enumerate()
                            .filter(|(_, e)| **e & crate::link::protocol::errors::FAULTS != 0)
                            .map(|(i, e)| format!("motor {} {}", i + 1, crate::console::view::error_names(*e)))
                            .collect();
                        r.faults.push(Event { time_s: at, what: format!("pack in fault: {}", motors.join(", ")) });
                    }
                    was_fault = fault;
                    if t.state == "Armed" {
                        for (m, f) in following.iter_mut().enumerate() {
                            if let (Some(&c), Some(&p)) = (t.commanded.get(m), t.position.get(m)) {
                                let e = (i64::from(c) - i64::from(p)).abs();
                                f.0 += 1;
                                f.1 = f.1.max(e);
                                f.2 += (e * e) as f64;
                            }
                        }
                    }
                    latest_positions = Some(t.position);
                }
                Record::Action(_) => r.actions += 1,
                Record::Log(l) => {
                    let text = l.text;
                    if text.contains("refused") || text.starts_with("cannot") || text.contains("FAILED") {
                        r.refusals.push(Event { time_s: at, what: text });
                    } else if text.starts_with("the pack reports a fault") {
                        // Already listed, with its motors, from the telemetry.
                    } else if text.contains("fault") || text.starts_with("STOP") || text.contains("halted") {
                        r.faults.push(Event { time_s: at, what: text });
                    }
                }
                Record::Link(l) => {
                    if l.event == "lost" {
                        r.link_stats.losses.push(Event { time_s: at, what: "link lost".into() });
                    } else if l.event == "back" {
                        r.link_stats.losses.push(Event { time_s: at, what: "link back".into() });
                    }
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
                    stage_names = p.stages;
                }
                Record::Run(run) => {
                    if run.state != "RUNNING" {
                        return;
                    }
                    let (Some(profile), Some(positions)) = (&profile, &latest_positions) else { return };
                    let Some(tip) = measured_tip(profile, run.arm, positions, &mut fits) else { return };
                    let planned = Vec3::new(run.planned_mm[0], run.planned_mm[1], run.planned_mm[2]);
                    let error = (tip - planned).norm();
                    let key = (run.stage, run.arm);
                    if stages.last().is_none_or(|(k, _)| *k != key) {
                        stages.push((key, Accumulator::default()));
                    }
                    if let Some((_, a)) = stages.last_mut() {
                        a.samples += 1;
                        a.sum += error;
                        a.max = a.max.max(error);
                    }
                }
                Record::Setpoint(_) => {}
            }
        }
    };
    for batch in rx {
        for (topic, time, data) in batch {
            each(topic, time, &data);
        }
    }
    let truncated =
        reader.join().map_err(|_| ReadError::Io { path: r.file.clone(), reason: "the reader failed".into() })??;
    r.truncated = truncated;
    r.duration_s = start.map_or(0.0, |s| last_time.saturating_sub(s) as f64 * 1e-9);
    let arm_name =
        |i: usize| profile.as_ref().and_then(|p| p.arms.get(i)).map_or(format!("arm {i}"), |a| a.name.clone());
    r.stages = stages
        .into_iter()
        .map(|((stage, arm), a)| StageError {
            stage: stage + 1,
            name: stage_names.get(stage).cloned().unwrap_or_default(),
            arm: arm_name(arm),
            samples: a.samples,
            mean_mm: if a.samples > 0 { a.sum / a.samples as f64 } else { 0.0 },
            max_mm: a.max,
        })
        .collect();
    r.following = following
        .into_iter()
        .enumerate()
        .map(|(m, (n, max, sq))| MotorFollowing {
            motor: m + 1,
            samples: n,
            max_counts: max,
            rms_counts: if n > 0 { (sq / n as f64).sqrt() } else { 0.0 },
        })
        .collect();
    r.setpoints = setpoints;
    Ok(r)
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
        if !self.stages.is_empty() {
            s += "  planned against measured tip (the reference prototype: 2.5 mm mean):\n";
            for st in &self.stages {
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
        s
    }
}
