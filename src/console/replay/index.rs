//! What a replay knows of its recording before it has read it all: where each
//! chunk is and when, every record that is not a setpoint or telemetry frame
//! (few, and all a seek needs besides the chunk it lands in), and the events
//! to seek to: messages, faults and stops, stage starts. A thread of its own
//! reads the file and fills it in, chunk by chunk, while the screen shows
//! what has been read.

use crate::record::chunks::{ChunkFile, ChunkSpan, Step};
use crate::record::read::parse;
use crate::record::{Record, SessionRecord, topic};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EventKind {
    /// A message the operator was shown.
    Message,
    /// The pack in fault, a stop, the link lost.
    Fault,
    /// A run starting a stage (or resuming one).
    Stage,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    /// Log time, ns since the UNIX epoch.
    pub time: u64,
    pub kind: EventKind,
    pub what: String,
}

#[derive(Debug, Default)]
pub struct Index {
    pub chunks: Vec<ChunkSpan>,
    /// Channels by id, as the file declares them.
    pub channels: BTreeMap<u16, String>,
    /// Every record but setpoints and telemetry, in file order.
    pub light: Vec<(u64, Record)>,
    pub events: Vec<Event>,
    pub session: Option<SessionRecord>,
    /// Log times of the first and last message read.
    pub first: Option<u64>,
    pub last: u64,
    /// Bytes of the file read so far, of `size`.
    pub read: u64,
    pub size: u64,
    /// The whole file has been read (or as much of it as can be).
    pub done: bool,
    /// The file ends inside a record: the console did not close it.
    pub cut: bool,
    /// Chunks that could not be read, with why.
    pub damaged: Vec<String>,
    /// Reading failed outright (the disk), with why.
    pub failed: Option<String>,
    /// Messages of channels this version does not know, or that did not parse.
    pub skipped: u64,
    was_fault: bool,
    running: Option<usize>,
    /// The stage of the last stage-start event: a run paused and resumed
    /// (or stepped) in one stage starts it only once.
    last_stage: Option<usize>,
    stages: Vec<String>,
}

impl Index {
    /// A record read: kept if it is light, and its events found.
    pub fn add(&mut self, time: u64, record: Record) {
        self.first.get_or_insert(time);
        self.last = self.last.max(time);
        match &record {
            Record::Telemetry(t) => return self.pack_state(time, &t.state),
            Record::Setpoint(_) => return,
            Record::Session(s) if self.session.is_none() => self.session = Some(s.clone()),
            Record::Log(l) => {
                let kind = if is_stop(&l.text) { EventKind::Fault } else { EventKind::Message };
                self.events.push(Event { time, kind, what: l.text.clone() });
            }
            Record::Link(l) if l.event == "lost" => {
                self.events.push(Event { time, kind: EventKind::Fault, what: "link lost".into() });
            }
            Record::Plan(p) => {
                self.stages.clone_from(&p.stages);
                self.running = None;
                self.last_stage = None;
            }
            Record::Run(r) => {
                let running = r.state == "RUNNING";
                if running && self.running != Some(r.stage) && self.last_stage != Some(r.stage) {
                    self.last_stage = Some(r.stage);
                    let name = self.stages.get(r.stage).map_or("", String::as_str);
                    let what = format!("stage {} of {}: {name}", r.stage + 1, self.stages.len());
                    self.events.push(Event { time, kind: EventKind::Stage, what });
                }
                self.running = running.then_some(r.stage);
            }
            _ => {}
        }
        self.light.push((time, record));
    }

    /// A telemetry frame's pack state: the edge into fault is an event.
    pub fn pack_state(&mut self, time: u64, state: &str) {
        self.first.get_or_insert(time);
        self.last = self.last.max(time);
        let fault = state == "Fault";
        if fault && !self.was_fault {
            self.events.push(Event { time, kind: EventKind::Fault, what: "the pack reports a fault".into() });
        }
        self.was_fault = fault;
    }

    /// The chunk a seek to `time` lands in: the last that starts at or before it.
    pub fn chunk_at(&self, time: u64) -> Option<usize> {
        if self.chunks.is_empty() {
            return None;
        }
        Some(self.chunks.partition_point(|c| c.start <= time).saturating_sub(1))
    }

    /// How much has been read, for the screen: `None` once it is all read.
    pub fn reading(&self) -> Option<f64> {
        (!self.done).then(|| if self.size > 0 { self.read as f64 / self.size as f64 } else { 0.0 })
    }
}

/// Messages that say the robot was stopped.
fn is_stop(text: &str) -> bool {
    // "E-STOP" since the stop latches; "STOP" in older recordings and the speed guard.
    text.starts_with("E-STOP")
        || text.starts_with("STOP")
        || text.starts_with("DISARMED")
        || text.starts_with("link lost")
}

/// The part of a telemetry frame the index reads (the rest is skipped unparsed).
#[derive(serde::Deserialize)]
struct StateOnly<'a> {
    #[serde(borrow)]
    state: std::borrow::Cow<'a, str>,
}

/// What one message of a chunk adds to the index.
enum Found {
    Light(Record),
    State(String),
    Skipped,
    /// The scene drawn for viewers: the replay draws its own.
    View,
}

/// Read `file` to its end into `index`, a chunk at a time, until `stop` is set.
pub fn read_into(mut file: ChunkFile, index: &Arc<Mutex<Index>>, stop: &AtomicBool) {
    let lock = || index.lock().unwrap_or_else(|p| p.into_inner());
    lock().size = file.size;
    let walked = file.walk(|step, file| {
        match step {
            Step::Chunk(span, messages) => {
                let found: Vec<(u64, Found)> = messages
                    .iter()
                    .map(|(channel, time, data)| {
                        let topic = file.channels.get(channel).map_or("", String::as_str);
                        let found = match topic {
                            topic::SETPOINT => Found::State(String::new()),
                            topic::TELEMETRY => match serde_json::from_slice::<StateOnly>(data) {
                                Ok(t) => Found::State(t.state.into_owned()),
                                Err(_) => Found::Skipped,
                            },
                            t if crate::viewer::topic::is_view(t) => Found::View,
                            _ => parse(topic, data).map_or(Found::Skipped, Found::Light),
                        };
                        (*time, found)
                    })
                    .collect();
                let mut index = lock();
                index.read = span.offset + span.len;
                // A chunk of the view's messages alone (the recorder writes them
                // apart) has nothing to replay: seeks never land in it.
                if !found.is_empty() && found.iter().all(|(_, f)| matches!(f, Found::View)) {
                    return !stop.load(Ordering::Relaxed);
                }
                for (time, found) in found {
                    match found {
                        Found::Light(record) => index.add(time, record),
                        // Setpoints only stretch the span.
                        Found::State(state) if state.is_empty() => {
                            index.first.get_or_insert(time);
                            index.last = index.last.max(time);
                        }
                        Found::State(state) => index.pack_state(time, &state),
                        Found::Skipped => index.skipped += 1,
                        Found::View => {}
                    }
                }
                index.channels.clone_from(&file.channels);
                index.read = span.offset + span.len;
                index.chunks.push(span);
            }
            Step::Damaged { offset, reason } => {
                lock().damaged.push(format!("the chunk at byte {offset} cannot be read ({reason}): skipped"));
            }
        }
        !stop.load(Ordering::Relaxed)
    });
    let mut index = lock();
    match walked {
        Ok(ending) => index.cut = ending.cut_at.is_some(),
        Err(e) => index.failed = Some(e.to_string()),
    }
    index.read = index.size;
    index.done = true;
}

#[cfg(test)]
mod tests {
    use super::{EventKind, Index};
    use crate::record::{Record, RunRecord};

    fn run(state: &str, stage: usize) -> Record {
        let (state, clock_s, arm, planned_mm, halted) = (state.into(), 0.0, 0, [0.0; 3], None);
        Record::Run(RunRecord { state, clock_s, stage, arm, planned_mm, halted })
    }

    #[test]
    fn a_stage_paused_and_resumed_starts_once() {
        let mut index = Index::default();
        for (t, (state, stage)) in [
            ("RUNNING", 0),
            ("PAUSED", 0),
            ("RUNNING", 0),
            ("RUNNING", 1),
            ("HALTED", 1),
            ("RUNNING", 1),
            ("RUNNING", 0),
        ]
        .into_iter()
        .enumerate()
        {
            index.add(t as u64, run(state, stage));
        }
        let starts: Vec<u64> = index.events.iter().filter(|e| e.kind == EventKind::Stage).map(|e| e.time).collect();
        // Stage 1, stage 2, and stage 1 again after a step back.
        assert_eq!(starts, [0, 3, 6]);
    }
}
