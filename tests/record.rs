//! Recording a session and reporting on it: the console's real loops on tokio
//! with the in-process mock pack run a short cut, refuse a jog, and see a fault;
//! the report finds the stages with their planned-against-measured error, the
//! following errors, the link, the fault and the refusal. A file cut short
//! (the console killed) still reads up to its last complete chunk.

mod common;
use common::live::{CutFile, Live};
use crossterm::event::{KeyCode, KeyModifiers};
use std::time::Duration;
use tendon::console::replay::Replay;
use tendon::console::sequence::RunState;
use tendon::link::protocol::{PackState, errors};
use tendon::pack::serve::{Impairments, in_process};
use tendon::pack::{Pack, PackConfig};
use tendon::profile::Profile;
use tendon::record::report::report;
use tendon::record::{QUEUE, Record, Recorder, SessionRecord};

fn temp(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("tendon-record-{}-{name}", std::process::id()))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recorded_session_reports_its_cut_its_fault_and_its_refusal() {
    let profile = Profile::builtin().expect("valid");
    let (link, running) = in_process(Pack::new(PackConfig::from_profile(&profile)), Impairments::default());
    let file = temp("session.mcap");
    let mut live = Live::start(link, 1000.0, Some(&file));
    live.until("telemetry", 2.0, |c| c.pack.is_some()).await;
    live.char('A');
    live.until("arming", 2.0, |c| c.pack.is_some_and(|t| t.state == PackState::Armed)).await;
    let cut = CutFile::new("recorded");
    live.load(&cut.0).await;
    live.char('r');
    tokio::time::sleep(Duration::from_millis(300)).await;
    // A jog while it runs is refused.
    live.key(KeyCode::Right, KeyModifiers::NONE);
    live.until("the cut", 20.0, |c| c.sequence.as_ref().is_some_and(|r| r.state == RunState::Finished)).await;
    // A motor overheats.
    running.pack.lock().expect("pack").inject(4, errors::OVER_TEMPERATURE);
    live.until("the fault", 2.0, |c| c.pack.is_some_and(|t| t.state == PackState::Fault)).await;
    // In fault the pack applies no setpoints: that is not a round trip growing.
    live.for_a_while(1.2, |_| {}).await;
    let recorder = live.recorder.clone().expect("recording");
    live.quit().await;
    assert_eq!(recorder.view().dropped, 0);

    let r = report(&file).expect("a report");
    assert!(!r.truncated);
    assert_eq!(r.runs.len(), 1, "{:#?}", r.runs);
    assert_eq!(r.runs[0].outcome, "finished");
    let names: Vec<(usize, &str)> = r.runs[0].stages.iter().map(|s| (s.stage, s.name.as_str())).collect();
    assert_eq!(names, [(1, "approach (left arm)"), (2, "cut (left arm)")], "{:#?}", r.runs);
    for s in &r.runs[0].stages {
        assert!(s.samples > 5 && s.mean_mm < 0.3 && s.max_mm < 1.0, "{s:?}");
    }
    assert!(r.following.iter().take(9).all(|f| f.samples > 100), "{:?}", r.following);
    assert!(r.faults.iter().any(|e| e.what.contains("pack in fault: motor 5 TEMP")), "{:?}", r.faults);
    let refusal = r.refusals.iter().find(|e| e.what.contains("a sequence is running")).expect("the refused jog");
    assert!(refusal.time_s > 0.0 && refusal.time_s < r.duration_s);
    // Every setpoint sent is in the file ...
    let recording = tendon::record::read::read(&file).expect("readable");
    let setpoints = recording.records.iter().filter(|(_, r)| matches!(r, Record::Setpoint(_))).count() as u64;
    assert_eq!(setpoints, r.setpoints);
    // ... and every other frame sent was a command (enable, and quitting's
    // quick-stop) or the hello before the pack's welcome, which goes out
    // instead of the first setpoint (again every 50 ms until welcomed: more
    // than one only on a machine too busy to answer within that).
    assert_eq!(r.link_stats.sessions, 1, "{:?}", r.link_stats);
    let hellos = r.link_stats.sent - setpoints - 2;
    assert!((1..=3).contains(&hellos), "{hellos} hellos: {:?}", r.link_stats);
    assert!(r.text().contains("planned against measured tip"));
    assert!(r.link_stats.round_trip_ms.is_some_and(|ms| ms < 20.0), "{:?}", r.link_stats.round_trip_ms);

    // Replayed, the screens' state ends as the session did; nothing is sent.
    let last_setpoint = recording.records.iter().rev().find_map(|(_, r)| match r {
        Record::Setpoint(s) => Some(s.positions.clone()),
        _ => None,
    });
    let last_telemetry = recording.records.iter().rev().find_map(|(_, r)| match r {
        Record::Telemetry(t) => Some(t.position.clone()),
        _ => None,
    });
    let (mut replay, mut console) = Replay::new("session.mcap".into(), recording).expect("a replay");
    replay.paused = true;
    replay.advance(&mut console, 5.0);
    assert_eq!(replay.clock, 0.0, "paused, the clock stands");
    replay.paused = false;
    while !replay.finished() {
        replay.advance(&mut console, 0.05);
    }
    assert_eq!(Some(console.commanded.to_vec()), last_setpoint);
    assert_eq!(console.pack.map(|t| t.motors.map(|m| m.position).to_vec()), last_telemetry);
    assert_eq!(console.pack.map(|t| t.state), Some(PackState::Fault));
    assert!(console.log.iter().any(|(_, m)| m == "operator pressed shift-a (arm)"), "{:?}", console.log);
    assert!(console.log.iter().any(|(_, m)| m.contains("a sequence is running")));
    assert_eq!(console.link.stats.sent, setpoints + 2 + hellos);
    let _ = std::fs::remove_file(file);
}

/// Where the loaded run's plan has it: (stage index, state).
fn run_at(c: &tendon::console::state::Console) -> Option<(usize, RunState)> {
    let run = c.sequence.as_ref()?;
    Some((run.place(&c.profile, run.clock)?.stage, run.state.clone()))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_report_tells_an_aborted_run_from_the_finished_one_after_it() {
    let profile = Profile::builtin().expect("valid");
    let (link, _running) = in_process(Pack::new(PackConfig::from_profile(&profile)), Impairments::default());
    let file = temp("two-runs.mcap");
    let mut live = Live::start(link, 1000.0, Some(&file));
    live.until("telemetry", 2.0, |c| c.pack.is_some()).await;
    live.char('A');
    live.until("arming", 2.0, |c| c.armed()).await;
    let cut = CutFile::new("two-runs");
    // The first run: into its cut, stopped there, then aborted.
    live.load(&cut.0).await;
    live.char('r');
    live.until("the cut stage", 10.0, |c| run_at(c).is_some_and(|(stage, _)| stage == 1)).await;
    live.for_a_while(0.5, |_| {}).await;
    live.key(KeyCode::Char(' '), KeyModifiers::NONE);
    live.until("the halt", 2.0, |c| run_at(c).is_some_and(|(_, s)| matches!(s, RunState::Paused { halted: Some(_) })))
        .await;
    // The halted state is recorded (20 times a second) before the abort.
    live.for_a_while(0.3, |_| {}).await;
    // Abort asks for a second press.
    live.char('x');
    live.char('x');
    live.until("the abort", 2.0, |c| run_at(c).is_some_and(|(_, s)| s == RunState::Aborted)).await;
    live.for_a_while(0.3, |_| {}).await;
    // The second: the stop reset, armed again, planned from where the first
    // left the arm, run to its end.
    // shift-r asks first: with Caps Lock on it would be r (run or pause).
    live.char('R');
    live.char('R');
    live.char('A');
    live.until("arming again", 2.0, |c| c.armed()).await;
    live.load(&cut.0).await;
    live.char('r');
    live.until("the second run", 30.0, |c| run_at(c).is_some_and(|(_, s)| s == RunState::Finished)).await;
    live.for_a_while(0.3, |_| {}).await;
    live.quit().await;

    let r = report(&file).expect("a report");
    assert_eq!(r.runs.len(), 2, "{:#?}", r.runs);
    let (first, second) = (&r.runs[0], &r.runs[1]);
    assert_eq!((first.run, first.outcome.as_str()), (1, "aborted"), "{first:#?}");
    assert_eq!(first.why, "aborted by the operator");
    // Its halt on the way, with the reason the console gave.
    assert_eq!(first.halts.len(), 1, "{first:#?}");
    assert_eq!(first.halts[0].what, "the operator pressed stop");
    assert_eq!((second.run, second.outcome.as_str()), (2, "finished"), "{second:#?}");
    assert!(second.halts.is_empty(), "{second:#?}");
    assert!(first.end_s < second.start_s, "{first:#?} {second:#?}");
    // Each run's own stages: both reached the cut; the aborted one spent less
    // of it there than the whole cut takes (14 mm at 2 mm/s).
    for run in [first, second] {
        let names: Vec<(usize, &str)> = run.stages.iter().map(|s| (s.stage, s.name.as_str())).collect();
        assert_eq!(names, [(1, "approach (left arm)"), (2, "cut (left arm)")], "{run:#?}");
        assert!(run.stages.iter().all(|s| s.samples > 0 && s.mean_mm < 0.5), "{run:#?}");
    }
    let cut_samples = |run: &tendon::record::report::RunReport| run.stages[1].samples;
    assert!(cut_samples(first) * 2 < cut_samples(second), "{first:#?} {second:#?}");
    let text = r.text();
    assert!(text.contains("run 1 of short cut"), "{text}");
    assert!(text.contains("ABORTED: aborted by the operator"), "{text}");
    assert!(text.contains("halted: the operator pressed stop"), "{text}");
    assert!(text.contains("run 2 of short cut") && text.contains("FINISHED: every stage done"), "{text}");
    let _ = std::fs::remove_file(file);
}

#[test]
fn a_recording_cut_short_reads_to_its_last_complete_chunk() {
    let file = temp("short.mcap");
    let about = SessionRecord {
        version: "test".into(),
        link: "-".into(),
        profile_source: "-".into(),
        profile_toml: String::new(),
    };
    let recorder = Recorder::start(&file, about, QUEUE).expect("a recording");
    for i in 0..3000u32 {
        recorder.record(Record::Log(tendon::record::LogRecord {
            console_time_s: f64::from(i),
            text: format!("line {i}"),
            severity: None,
        }));
        if i == 1500 {
            // The writer closes a chunk every second.
            std::thread::sleep(Duration::from_millis(1300));
        }
    }
    recorder.finish();
    let whole = std::fs::read(&file).expect("written");
    let full = tendon::record::read::read(&file).expect("readable");
    assert_eq!(full.records.len(), 3001);
    // As if killed: the end of the file missing, the last chunk cut in half.
    let cut = temp("cut.mcap");
    std::fs::write(&cut, &whole[..whole.len() / 2]).expect("written");
    let partial = tendon::record::read::read(&cut).expect("still readable");
    assert!(partial.truncated);
    // The first second's chunk at least.
    assert!(partial.records.len() >= 1502 && partial.records.len() < 3001, "{}", partial.records.len());
    assert_eq!(partial.records[..], full.records[..partial.records.len()]);
    let _ = std::fs::remove_file(file);
    let _ = std::fs::remove_file(cut);
}

fn about() -> SessionRecord {
    SessionRecord { version: "test".into(), link: "-".into(), profile_source: "-".into(), profile_toml: String::new() }
}

/// A console restarted at once (after a crash, say) starts a new file: the
/// default names are unique, however close together the consoles start.
#[test]
fn recorders_started_in_the_same_second_get_files_of_their_own() {
    let dir = temp("same-second");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    let mut paths = Vec::new();
    for i in 0..5 {
        let path = tendon::record::new_session_path(&dir);
        let recorder = Recorder::start(&path, about(), QUEUE).expect("a new file");
        recorder.record(Record::Log(tendon::record::LogRecord {
            console_time_s: 0.0,
            text: format!("session {i}"),
            severity: None,
        }));
        recorder.finish();
        paths.push(path);
    }
    let mut names: Vec<_> = paths.iter().map(|p| p.file_name().expect("a name").to_owned()).collect();
    names.sort();
    names.dedup();
    assert_eq!(names.len(), 5, "{paths:?}");
    for (i, path) in paths.iter().enumerate() {
        let name = path.file_name().and_then(|n| n.to_str()).expect("utf-8");
        assert!(name.starts_with("session-") && name.ends_with(".mcap"), "{name}");
        let recording = tendon::record::read::read(path).expect("readable");
        let said = format!("session {i}");
        assert!(recording.records.iter().any(|(_, r)| matches!(r, Record::Log(l) if l.text == said)), "{name}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_existing_file_is_never_truncated() {
    let file = temp("existing.mcap");
    std::fs::write(&file, b"the last session, up to its crash").expect("written");
    let error = Recorder::start(&file, about(), QUEUE).expect_err("refused");
    assert_eq!(error.kind(), std::io::ErrorKind::AlreadyExists);
    assert_eq!(std::fs::read(&file).expect("still there"), b"the last session, up to its crash");
    let _ = std::fs::remove_file(file);
}

#[test]
fn a_recorded_profile_that_no_longer_validates_is_replayed_on_the_built_in_one_and_says_so() {
    use tendon::record::{Record, SessionRecord, read::Recording};
    // An older recording whose profile lacks accel_mm_s2 (it was not required then).
    let old = tendon::profile::BUILTIN_TEXT.replace(", accel_mm_s2 = 200.0 }", " }");
    let session = SessionRecord {
        version: "0.0.9".into(),
        link: "mock".into(),
        profile_source: "old.toml".into(),
        profile_toml: old,
    };
    let recording = Recording { records: vec![(0, Record::Session(session))], skipped: 0, truncated: false };
    let (_, console) = tendon::console::replay::Replay::new("old.mcap".into(), recording).expect("replays");
    let said: Vec<&str> = console.log.iter().map(|(_, m)| m.as_str()).collect();
    assert!(
        said.iter()
            .any(|m| m.starts_with("the recorded profile no longer validates (old.toml:") && m.contains("accel_mm_s2")),
        "{said:?}"
    );
}
