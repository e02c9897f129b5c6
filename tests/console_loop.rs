//! The console's controller (its own thread and runtime) against the
//! in-process mock pack, with keys sent as the terminal sends them: a jog
//! reaches the motors; losing the pack disarms within the timeout and nothing
//! moves until the operator arms again; the file prompt keeps its keys; the
//! recording holds what was said when it was said.

mod common;
use common::live::Live;
use crossterm::event::{KeyCode, KeyModifiers};
use std::time::{Duration, Instant};
use tendon::link::protocol::PackState;
use tendon::pack::serve::{Impairments, in_process};
use tendon::pack::{Pack, PackConfig};
use tendon::profile::Profile;
use tendon::record::Record;

const TIMEOUT: Duration = Duration::from_millis(250);

fn recording(name: &str) -> std::path::PathBuf {
    let file = std::env::temp_dir().join(format!("tendon-loop-{}-{name}.mcap", std::process::id()));
    let _ = std::fs::remove_file(&file);
    file
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn keys_reach_the_motors_and_a_lost_pack_disarms_the_console() {
    let profile = Profile::builtin().expect("valid");
    let (link, running) = in_process(Pack::new(PackConfig::from_profile(&profile)), Impairments::default());
    let file = recording("keys");
    let mut live = Live::start(link, 1000.0, Some(&file));
    live.until("first telemetry", 2.0, |c| c.pack.is_some()).await;
    assert!(!live.char('A'));
    live.until("arming", 2.0, |c| c.armed() && c.pack.is_some_and(|t| t.state == PackState::Armed)).await;
    let z = live.console().arms[0].target.position.z;
    for _ in 0..3 {
        live.key(KeyCode::PageDown, KeyModifiers::NONE);
    }
    live.until("three solved steps", 2.0, |c| (c.arms[0].target.position.z - (z - 3.0)).abs() < 1e-9).await;
    // The stream moves the motors there within the cable limits; the pack follows.
    live.until("the motors following", 5.0, |c| {
        let Some(t) = c.pack.as_ref() else { return false };
        let moved = c.commanded.iter().take(9).any(|&p| p.abs() > 50);
        moved
            && c.arms[0].moving.is_none()
            && c.commanded.iter().zip(&t.motors).all(|(&p, m)| (p - m.position).abs() <= 3)
    })
    .await;
    assert!(live.console().link.stats.received > 100, "the controller copies the link's statistics");

    // The pack goes silent: the console disarms within its timeout and says so.
    let lost_at = Instant::now();
    drop(running);
    live.until("link loss", 2.0, |c| c.link_lost && !c.armed()).await;
    let waited = lost_at.elapsed();
    assert!(waited >= TIMEOUT.mul_f64(0.9), "declared lost after only {waited:?}");
    live.key(KeyCode::PageDown, KeyModifiers::NONE);
    assert!(live.console().log.iter().any(|(_, m)| m.contains("refused: link lost")), "{:?}", live.console().log);

    // Quitting sends a quick-stop and ends the controller.
    assert!(live.char('q'));
    let recorder = live.recorder.clone().expect("recording");
    live.quit().await;

    // The recording holds every key, every message, and the link's loss.
    let view = recorder.view();
    assert_eq!(view.dropped, 0);
    let recording = tendon::record::read::read(&file).expect("readable");
    assert!(!recording.truncated);
    let count = |f: &dyn Fn(&Record) -> bool| recording.records.iter().filter(|(_, r)| f(r)).count();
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
    assert!(count(&|r| matches!(r, Record::Log(l) if l.text.contains("refused: link lost"))) == 1);
    assert!(count(&|r| matches!(r, Record::Telemetry(_))) > 100);
    // Every setpoint that enabled motion was sent while the pack said ARMED.
    assert!(count(&|r| matches!(r, Record::Setpoint(s) if s.motion_enabled)) > 100);
    let times: Vec<u64> = recording.records.iter().map(|(t, _)| *t).collect();
    assert!(times.windows(2).all(|w| w[1] >= w[0]), "log times in order");
    let _ = std::fs::remove_file(file);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn keys_typed_in_the_file_prompt_are_its_text_even_q() {
    let profile = Profile::builtin().expect("valid");
    let (link, _running) = in_process(Pack::new(PackConfig::from_profile(&profile)), Impairments::default());
    let mut live = Live::start(link, 1000.0, None);
    live.until("first telemetry", 2.0, |c| c.pack.is_some()).await;
    live.char('p');
    assert_eq!(live.console().prompt.as_deref(), Some(""));
    for c in "quit.toml".chars() {
        assert!(!live.char(c), "{c:?} in the prompt quit the console");
    }
    assert_eq!(live.console().prompt.as_deref(), Some("quit.toml"));
    // Escape closes the prompt; q quits again.
    live.key(KeyCode::Esc, KeyModifiers::NONE);
    assert_eq!(live.console().prompt, None);
    assert!(live.char('q'));
    live.quit().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_stop_key_in_the_prompt_stops_and_the_stop_is_recorded_at_once() {
    let profile = Profile::builtin().expect("valid");
    let (link, _running) = in_process(Pack::new(PackConfig::from_profile(&profile)), Impairments::default());
    let file = recording("stop");
    let mut live = Live::start(link, 1000.0, Some(&file));
    live.until("first telemetry", 2.0, |c| c.pack.is_some()).await;
    live.char('A');
    live.until("armed", 2.0, |c| c.armed()).await;
    live.char('p');
    // A space is text in the prompt (a path may hold one); escape, the other
    // stop key, cancels it and stops.
    live.char(' ');
    assert_eq!(live.console().prompt.as_deref(), Some(" "));
    assert!(live.console().armed());
    live.key(KeyCode::Esc, KeyModifiers::NONE);
    let c = live.console();
    assert!(!c.armed() && c.prompt.is_none() && c.estop());
    // No frame has been drawn since: the message is in the recording already.
    let recorder = live.recorder.clone().expect("recording");
    let said = c.log.back().map(|(_, m)| m.text.clone()).unwrap_or_default();
    assert!(said.starts_with("E-STOP"), "{said}");
    drop(c);
    // Killed now, the recording still has it: read what the writer has flushed.
    recorder.finish();
    let recording = tendon::record::read::read(&file).expect("readable");
    assert!(recording.records.iter().any(|(_, r)| matches!(r, Record::Log(l) if l.text == said)));
    let _ = std::fs::remove_file(file);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stop_that_cannot_be_sent_is_said_and_a_silent_stream_is_shown_stalled() {
    let profile = Profile::builtin().expect("valid");
    let (link, running) = in_process(Pack::new(PackConfig::from_profile(&profile)), Impairments::default());
    let mut live = Live::start(link, 1000.0, None);
    live.until("first telemetry", 2.0, |c| c.pack.is_some()).await;
    // The pack's end of the link goes away: the stop cannot be sent, and the
    // operator is told so rather than the failure being dropped.
    drop(running);
    tokio::time::sleep(Duration::from_millis(20)).await;
    live.char(' ');
    let c = live.console();
    assert!(c.log.iter().any(|(_, m)| m.starts_with("command not sent")), "{:?}", c.log);
    // A snapshot older than the stall limit is shown as a stalled stream.
    let snapshot = live.console();
    assert!(tendon::console::run::stalled(&snapshot, snapshot.at).is_none());
    let later = snapshot.at + tendon::console::run::STALLED + Duration::from_millis(100);
    let banner = tendon::console::run::stalled(&snapshot, later).expect("stalled");
    assert!(banner.starts_with("STREAM STALLED for 0.6 s"), "{banner}");
    live.quit().await;
}

/// Issue 22, finding 3: keys that come together (text pasted into a terminal
/// without bracketed paste) answer no question and do nothing but stop: the
/// question before them goes, and the operator is told once.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_burst_of_keys_answers_no_question_and_only_stops() {
    let profile = Profile::builtin().expect("valid");
    let (link, _running) = in_process(Pack::new(PackConfig::from_profile(&profile)), Impairments::default());
    let mut live = Live::start(link, 1000.0, None);
    live.until("first telemetry", 2.0, |c| c.pack.is_some()).await;
    live.char('A');
    live.until("arming", 2.0, |c| c.armed()).await;
    // Armed, q asks; "qq" pasted neither quits nor leaves the question open.
    assert!(!live.char('q'));
    assert!(live.console().confirm.is_some(), "{:?}", live.console().log.back());
    assert!(!live.burst("qq"), "a burst answered the question");
    live.until("the burst told", 1.0, |c| {
        c.log.back().is_some_and(|(_, m)| m.starts_with("ignored 2 keys that came faster than anyone types"))
    })
    .await;
    let c = live.console();
    let said = &c.log.back().expect("said").1;
    assert!(said.contains("and the question before them (not done: quit"), "{said}");
    assert!(c.confirm.is_none() && c.armed(), "{:?}", c.log);
    // Only a burst's first key acts (nothing showed it to be one yet): the
    // step goes one smaller, not two smaller and two larger; a stop in a
    // burst stops.
    assert_eq!(c.step, 1);
    live.burst("[[]]");
    live.for_a_while(0.2, |_| {}).await;
    assert_eq!(live.console().step, 0);
    assert!(live.console().armed());
    live.burst("xx x");
    live.until("the stop", 1.0, |c| c.estop() && !c.armed()).await;
    assert!(live.char('q'));
    live.quit().await;
}
