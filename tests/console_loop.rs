//! The console's link loop (`drive`) on tokio against the in-process mock pack,
//! with keys going through `press` as the terminal loop sends them: a jog reaches
//! the motors; losing the pack disarms within the timeout and nothing moves
//! until the operator arms again.

use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tendon::console::keymap::Keymap;
use tendon::console::run::{Session, Shared, drive, lock};
use tendon::console::state::Console;
use tendon::link::protocol::PackState;
use tendon::mock::serve::{Impairments, in_process};
use tendon::mock::{Pack, PackConfig};
use tendon::profile::Profile;
use tendon::record::{QUEUE, Record, Recorder, SessionRecord};
use tokio::sync::mpsc;

const TIMEOUT: Duration = Duration::from_millis(250);

async fn until(what: &str, seconds: f64, shared: &Shared, done: impl Fn(&Console) -> bool) {
    let start = Instant::now();
    while !done(&lock(shared)) {
        assert!(
            start.elapsed().as_secs_f64() < seconds,
            "{what} did not happen in {seconds} s: {:?}",
            lock(shared).log
        );
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
}

fn key(code: KeyCode, modifiers: KeyModifiers) -> KeyEvent {
    KeyEvent::new(code, modifiers)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn keys_reach_the_motors_and_a_lost_pack_disarms_the_console() {
    let profile = Profile::builtin().expect("valid");
    let keymap = Keymap::builtin().expect("valid");
    let (link, running) = in_process(Pack::new(PackConfig::from_profile(&profile)), Impairments::default());
    let shared: Shared = Arc::new(Mutex::new(Console::new(profile)));
    let (commands, outgoing) = mpsc::unbounded_channel();
    let file = std::env::temp_dir().join(format!("tendon-loop-{}.mcap", std::process::id()));
    let about = SessionRecord {
        version: "test".into(),
        link: "mock".into(),
        profile_source: "built-in".into(),
        profile_toml: String::new(),
    };
    let recorder = Arc::new(Recorder::start(&file, about, QUEUE).expect("a recording"));
    let session = Session { shared: shared.clone(), commands, recorder: Some(recorder.clone()) };
    let stream =
        tokio::spawn(drive(link, shared.clone(), outgoing, Some(recorder.clone()), Duration::from_millis(1), TIMEOUT));

    until("first telemetry", 2.0, &shared, |c| c.pack.is_some()).await;
    assert!(!session.press(&keymap, &key(KeyCode::Char('A'), KeyModifiers::SHIFT)));
    until("arming", 2.0, &shared, |c| c.pack.is_some_and(|t| t.state == PackState::Armed)).await;
    let z = lock(&shared).arms[0].target.position.z;
    for _ in 0..3 {
        session.press(&keymap, &key(KeyCode::PageDown, KeyModifiers::NONE));
    }
    assert!((lock(&shared).arms[0].target.position.z - (z - 3.0)).abs() < 1e-9);
    // The stream moves the motors there at the cable speed limit; the pack follows.
    until("the motors following", 5.0, &shared, |c| {
        let Some(t) = c.pack.as_ref() else { return false };
        let moved = c.commanded.iter().take(9).any(|&p| p.abs() > 50);
        moved && c.commanded.iter().zip(&t.motors).all(|(&p, m)| (p - m.position).abs() <= 3)
    })
    .await;
    assert!(lock(&shared).link.stats.received > 100, "the loop copies the link's statistics");

    // The pack goes silent: the console disarms within its timeout and says so.
    let lost_at = Instant::now();
    drop(running);
    until("link loss", 2.0, &shared, |c| c.link_lost && !c.armed).await;
    let waited = lost_at.elapsed();
    assert!(waited >= TIMEOUT.mul_f64(0.9), "declared lost after only {waited:?}");
    let held = lock(&shared).commanded;
    session.press(&keymap, &key(KeyCode::PageDown, KeyModifiers::NONE));
    tokio::time::sleep(Duration::from_millis(50)).await;
    assert_eq!(lock(&shared).commanded, held, "nothing moves while the link is lost");
    assert!(lock(&shared).log.iter().any(|(_, m)| m.contains("link lost")));

    // Quitting queues a quick-stop; closing the command channel ends the loop.
    assert!(session.press(&keymap, &key(KeyCode::Char('q'), KeyModifiers::NONE)));
    drop(session);
    tokio::time::timeout(Duration::from_secs(2), stream).await.expect("the loop ends").expect("no panic");

    // The recording holds every setpoint sent, every key, and the link's loss.
    recorder.finish();
    let view = recorder.view();
    assert_eq!(view.dropped, 0);
    let recording = tendon::record::read::read(&file).expect("readable");
    assert!(!recording.truncated);
    let count = |f: &dyn Fn(&Record) -> bool| recording.records.iter().filter(|(_, r)| f(r)).count();
    let setpoints = count(&|r| matches!(r, Record::Setpoint(_)));
    let sent = lock(&shared).link.stats.sent as usize;
    // Sent: setpoints and two commands (enable, quick-stop); the console's copy of
    // the statistics is at most one tick old.
    assert!(setpoints + 2 >= sent && setpoints + 2 <= sent + 1, "{setpoints} setpoints recorded, {sent} frames sent");
    let actions: Vec<String> = recording
        .records
        .iter()
        .filter_map(|(_, r)| match r {
            Record::Action(a) => Some(a.action.clone()),
            _ => None,
        })
        .collect();
    assert_eq!(actions, ["arm", "jog_z_minus", "jog_z_minus", "jog_z_minus", "jog_z_minus", "quit"]);
    assert!(recording.records.iter().any(|(_, r)| matches!(r, Record::Link(l) if l.event == "lost")));
    assert!(count(&|r| matches!(r, Record::Telemetry(_))) > 100);
    let times: Vec<u64> = recording.records.iter().map(|(t, _)| *t).collect();
    assert!(times.windows(2).all(|w| w[1] >= w[0]), "log times in order");
    let _ = std::fs::remove_file(file);
}
