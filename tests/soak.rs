//! The soak: the console streaming at 500 Hz to the mock pack (1% of frames
//! lost each way) while a scripted operator jogs and runs a cut, again and
//! again, recording all of it. Afterwards: no frame lost beyond what was
//! injected, memory flat, and the recording holds every setpoint.
//!
//! A minute by default; `TENDON_SOAK_SECONDS=3600` for an hour.

mod common;
use common::live::{CutFile, Live};
use crossterm::event::{KeyCode, KeyModifiers};
use std::time::Instant;
use tendon::console::sequence::RunState;
use tendon::link::protocol::PackState;
use tendon::pack::serve::{Impairments, in_process};
use tendon::pack::{Pack, PackConfig};
use tendon::profile::Profile;
use tendon::record::Record;

/// Resident memory, bytes (Linux).
fn resident() -> u64 {
    let statm = std::fs::read_to_string("/proc/self/statm").unwrap_or_default();
    statm.split_whitespace().nth(1).and_then(|p| p.parse::<u64>().ok()).unwrap_or(0) * 4096
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_soak_of_jogs_and_cuts_at_500_hz() {
    let seconds: f64 = std::env::var("TENDON_SOAK_SECONDS").ok().and_then(|s| s.parse().ok()).unwrap_or(60.0);
    let profile = Profile::builtin().expect("valid");
    let impairments = Impairments { drop: 0.01, seed: 11, ..Impairments::default() };
    let (link, running) = in_process(Pack::new(PackConfig::from_profile(&profile)), impairments);
    let file = std::env::temp_dir().join(format!("tendon-soak-{}.mcap", std::process::id()));
    let mut live = Live::start(link, 500.0, Some(&file));
    live.until("telemetry", 2.0, |c| c.pack.is_some()).await;
    let arm = async |live: &mut Live| {
        for _ in 0..20 {
            live.char('A');
            live.for_a_while(0.2, |_| {}).await;
            if live.console().pack.is_some_and(|t| t.state == PackState::Armed) {
                return;
            }
        }
        panic!("never armed: {:?}", live.console().log);
    };
    arm(&mut live).await;
    let cut = CutFile::new("soak");
    let start = Instant::now();
    let mut baseline = None;
    let mut runs = 0;
    let mut jogs = 0;
    while start.elapsed().as_secs_f64() < seconds {
        // The operator jogs out and back, then runs the cut from there.
        for key in [KeyCode::PageDown, KeyCode::Right, KeyCode::Left, KeyCode::PageUp] {
            live.key(key, KeyModifiers::NONE);
            jogs += 1;
            live.for_a_while(0.3, |_| {}).await;
        }
        live.for_a_while(0.5, |_| {}).await;
        live.load(&cut.0).await;
        live.char('r');
        live.until("a cut", 30.0, |c| {
            c.sequence.as_ref().is_some_and(|r| r.state != RunState::Running && r.state != RunState::Ready)
        })
        .await;
        let state = live.console().sequence.as_ref().map(|r| r.state.clone());
        assert_eq!(state, Some(RunState::Finished), "{:?}", live.console().log);
        runs += 1;
        // Memory after the first round, when every buffer has reached its size.
        baseline.get_or_insert_with(resident);
    }
    let before = baseline.unwrap_or_else(resident);
    let after = resident();
    let (stats, pack_lost) = {
        let c = live.console();
        (c.link.stats.clone(), running.pack.lock().expect("pack").stats.lost)
    };
    let counts = *running.counts.lock().expect("counts");
    let recorder = live.recorder.clone().expect("recording");
    live.quit().await;

    assert!(runs >= 2, "{runs} cuts");
    assert!(jogs >= 8);
    // Nothing lost beyond what the mock dropped, either way.
    assert!(stats.lost <= counts.dropped_out, "console lost {} of {} dropped", stats.lost, counts.dropped_out);
    assert!(pack_lost <= counts.dropped_in, "pack lost {pack_lost} of {} dropped", counts.dropped_in);
    assert!(stats.lost > 0 && counts.dropped_in > 0, "the loss was injected");
    let grown = after.saturating_sub(before);
    assert!(grown < 16 << 20, "memory grew {} MiB", grown >> 20);
    // Every setpoint is in the recording: all frames sent but the two commands
    // (arm, and quitting's quick-stop), any re-arms, and the hello before the
    // pack's welcome (sent instead of the first setpoint; again after 50 ms
    // should it or its welcome be among the 1% lost).
    let view = recorder.view();
    assert_eq!(view.dropped, 0, "{view:?}");
    let recording = tendon::record::read::read(&file).expect("readable");
    let setpoints = recording.records.iter().filter(|(_, r)| matches!(r, Record::Setpoint(_))).count() as u64;
    let actions = recording
        .records
        .iter()
        .filter(|(_, r)| matches!(r, Record::Action(a) if a.action == "arm" || a.action == "quit"))
        .count() as u64;
    // The link's own final count, recorded as the loop ended.
    let sent = recording
        .records
        .iter()
        .rev()
        .find_map(|(_, r)| match r {
            Record::Link(l) => Some(l.sent),
            _ => None,
        })
        .expect("the final link count");
    let hellos = sent - setpoints - actions;
    assert!((1..=3).contains(&hellos), "{setpoints} setpoints, {actions} commands, {sent} sent");
    let expected = seconds * 500.0;
    assert!(setpoints as f64 > 0.9 * expected, "{setpoints} setpoints in {seconds} s at 500 Hz");
    let _ = std::fs::remove_file(file);
}
