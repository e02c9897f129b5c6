//! Recording a session and reporting on it: the console's real loops on tokio
//! with the in-process mock pack run a short cut, refuse a jog, and see a fault;
//! the report finds the stages with their planned-against-measured error, the
//! following errors, the link, the fault and the refusal. A file cut short
//! (the console killed) still reads up to its last complete chunk.

use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tendon::console::keymap::Keymap;
use tendon::console::run::{Session, Shared, drive, lock, record_frame};
use tendon::console::sequence::RunState;
use tendon::console::state::Console;
use tendon::link::protocol::{PackState, errors};
use tendon::mock::serve::{Impairments, in_process};
use tendon::mock::{Pack, PackConfig};
use tendon::profile::{BUILTIN_TEXT, Profile};
use tendon::record::report::report;
use tendon::record::{QUEUE, Record, Recorder, SessionRecord};
use tokio::sync::mpsc;

const CUT: &str = r#"
name = "short cut"
tool_axis = [0.0, 0.0, 1.0]
[[stages]]
kind = "approach"
arm = "left"
feed_mm_s = 5.0
waypoints = [[-80.0, 0.0, 574.0]]
[[stages]]
kind = "cut"
arm = "left"
feed_mm_s = 2.0
waypoints = [[-76.0, 0.0, 574.0], [-76.0, 4.0, 574.0]]
"#;

fn temp(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("tendon-record-{}-{name}", std::process::id()))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recorded_session_reports_its_cut_its_fault_and_its_refusal() {
    let profile = Profile::builtin().expect("valid");
    let keymap = Keymap::builtin().expect("valid");
    let (link, running) = in_process(Pack::new(PackConfig::from_profile(&profile)), Impairments::default());
    let shared: Shared = Arc::new(Mutex::new(Console::new(profile)));
    let file = temp("session.mcap");
    let about = SessionRecord {
        version: "test".into(),
        link: "mock".into(),
        profile_source: "built-in".into(),
        profile_toml: BUILTIN_TEXT.into(),
    };
    let recorder = Arc::new(Recorder::start(&file, about, QUEUE).expect("a recording"));
    let (commands, outgoing) = mpsc::unbounded_channel();
    let stream = tokio::spawn(drive(
        link,
        shared.clone(),
        outgoing,
        Some(recorder.clone()),
        Duration::from_millis(1),
        Duration::from_millis(250),
    ));
    let session = Session { shared: shared.clone(), commands, recorder: Some(recorder.clone()) };
    let key = |code, modifiers| KeyEvent::new(code, modifiers);
    let mut logged = 0;
    // What the terminal loop does every frame: fit, record.
    let frame = |logged: &mut u64| {
        let snapshot = {
            let mut c = lock(&shared);
            c.refresh_measured();
            c.clone()
        };
        record_frame(&recorder, &snapshot, logged);
    };
    let until = async |what: &str, seconds: f64, logged: &mut u64, done: &dyn Fn(&Console) -> bool| {
        let start = Instant::now();
        while !done(&lock(&shared)) {
            assert!(start.elapsed().as_secs_f64() < seconds, "{what} did not happen: {:?}", lock(&shared).log);
            tokio::time::sleep(Duration::from_millis(50)).await;
            frame(logged);
        }
    };
    until("telemetry", 2.0, &mut logged, &|c| c.pack.is_some()).await;
    session.press(&keymap, &key(KeyCode::Char('A'), KeyModifiers::SHIFT));
    until("arming", 2.0, &mut logged, &|c| c.pack.is_some_and(|t| t.state == PackState::Armed)).await;
    let cut = temp("cut.toml");
    std::fs::write(&cut, CUT).expect("written");
    session.load(&cut);
    session.press(&keymap, &key(KeyCode::Char('r'), KeyModifiers::NONE));
    tokio::time::sleep(Duration::from_millis(300)).await;
    // A jog while it runs is refused.
    session.press(&keymap, &key(KeyCode::Right, KeyModifiers::NONE));
    until("the cut", 20.0, &mut logged, &|c| c.sequence.as_ref().is_some_and(|r| r.state == RunState::Finished)).await;
    // A motor overheats.
    running.pack.lock().expect("pack").inject(4, errors::OVER_TEMPERATURE);
    until("the fault", 2.0, &mut logged, &|c| c.pack.is_some_and(|t| t.state == PackState::Fault)).await;
    frame(&mut logged);
    session.press(&keymap, &key(KeyCode::Char('q'), KeyModifiers::NONE));
    drop(session);
    tokio::time::timeout(Duration::from_secs(2), stream).await.expect("the loop ends").expect("no panic");
    recorder.finish();
    assert_eq!(recorder.view().dropped, 0);

    let r = report(&file).expect("a report");
    assert!(!r.truncated);
    let names: Vec<(usize, &str)> = r.stages.iter().map(|s| (s.stage, s.name.as_str())).collect();
    assert_eq!(names, [(1, "approach (left arm)"), (2, "cut (left arm)")], "{:#?}", r.stages);
    for s in &r.stages {
        assert!(s.samples > 5 && s.mean_mm < 0.3 && s.max_mm < 1.0, "{s:?}");
    }
    assert!(r.following.iter().take(9).all(|f| f.samples > 100), "{:?}", r.following);
    assert!(r.faults.iter().any(|e| e.what.contains("pack in fault: motor 5 TEMP")), "{:?}", r.faults);
    assert!(r.refusals.iter().any(|e| e.what.contains("a sequence is running")), "{:?}", r.refusals);
    let refusal = r.refusals.iter().find(|e| e.what.contains("a sequence is running")).expect("refusal");
    assert!(refusal.time_s > 0.0 && refusal.time_s < r.duration_s);
    // Every setpoint sent is in the file.
    let recording = tendon::record::read::read(&file).expect("readable");
    let setpoints = recording.records.iter().filter(|(_, r)| matches!(r, Record::Setpoint(_))).count() as u64;
    assert_eq!(setpoints, r.setpoints);
    // ... and every other frame sent was a command: enable, and quitting's quick-stop.
    assert_eq!(r.link_stats.sent, setpoints + 2, "{:?}", r.link_stats);
    assert!(r.text().contains("planned against measured tip"));
    let _ = std::fs::remove_file(file);
    let _ = std::fs::remove_file(cut);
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
        recorder
            .record(Record::Log(tendon::record::LogRecord { console_time_s: f64::from(i), text: format!("line {i}") }));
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
