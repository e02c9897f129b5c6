//! Replay as an operator uses it: a recording made to a script (its events at
//! known times) opens on its first chunk while the rest is read, seeks to each
//! message, fault and stage start and back, plays at 1/8x to 64x, lists its
//! own keys in its help, shows the recorded plan in its sequence panel, and
//! reads a recording cut short or damaged up to what can be read, saying so.

mod common;
use common::synthetic::{self, ARMED_AT, FAULT_AT, PLANNED_AT, STAGES_AT, STOP_AT, STOP_TEXT};
use ratatui::Terminal;
use ratatui::backend::TestBackend;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use tendon::console::action::Action;
use tendon::console::keymap::Keymap;
use tendon::console::replay::Replay;
use tendon::console::replay::keys::ReplayAction;
use tendon::console::state::{Console, Panel};
use tendon::console::view::{Theme, draw};
use tendon::link::protocol::PackState;

const RATE: f64 = 200.0;
const SECONDS: f64 = 40.0;

struct Temp(PathBuf);

impl Temp {
    fn new(name: &str) -> Temp {
        Temp(std::env::temp_dir().join(format!("tendon-replay-{}-{name}.mcap", std::process::id())))
    }
}

impl Drop for Temp {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

fn scripted(name: &str) -> Temp {
    let file = Temp::new(name);
    synthetic::write(&file.0, SECONDS, RATE);
    file
}

/// Open, and wait until the reader has read the whole file.
fn opened(path: &Path) -> (Replay, Console) {
    let (mut replay, mut console) = Replay::open(path).expect("a replay");
    replay.use_keymap(&mut console, &Keymap::builtin().expect("valid"));
    let start = Instant::now();
    while replay.reading().is_some() {
        assert!(start.elapsed() < Duration::from_secs(20), "the reader never finished");
        std::thread::sleep(Duration::from_millis(5));
    }
    (replay, console)
}

fn screen(replay: &Replay, console: &mut Console, width: u16, height: u16) -> Vec<String> {
    console.banner = Some(replay.status());
    let keymap = Keymap::builtin().expect("valid");
    let mut terminal = Terminal::new(TestBackend::new(width, height)).expect("a test terminal");
    terminal.draw(|f| draw(f, console, &keymap, &Theme { color: true })).expect("drawn");
    let buffer = terminal.backend().buffer();
    (0..height).map(|y| (0..width).map(|x| buffer[(x, y)].symbol()).collect()).collect()
}

fn assert_at(replay: &Replay, seconds: f64) {
    // The clock counts from the session record, written microseconds before the script's zero.
    assert!((replay.clock - seconds).abs() < 2e-3, "at {} s, not {seconds} s", replay.clock);
}

fn last_said(console: &Console) -> &str {
    console.log.back().map_or("", |(_, m)| m.as_str())
}

#[test]
fn a_replay_opens_on_its_first_chunk_and_reads_the_rest_on() {
    let file = scripted("open");
    let (mut replay, mut console) = Replay::open(&file.0).expect("a replay");
    // Drawable at once, whatever has been read.
    replay.advance(&mut console, 0.0);
    let first = screen(&replay, &mut console, 80, 24);
    assert!(first[0].starts_with("[REPLAY 0.0/"), "{}", first[0]);
    let start = Instant::now();
    while replay.reading().is_some() {
        assert!(start.elapsed() < Duration::from_secs(20), "the reader never finished");
        std::thread::sleep(Duration::from_millis(5));
    }
    let last_sample = (SECONDS * RATE - 1.0) / RATE;
    assert!((replay.duration() - last_sample).abs() < 2e-3, "{} s", replay.duration());
    assert!(!replay.status().contains("reading"), "{}", replay.status());
}

#[test]
fn seeking_goes_to_each_event_fault_and_stage_and_back() {
    let file = scripted("seek");
    let (mut replay, mut console) = opened(&file.0);
    replay.key(&mut console, ReplayAction::NextEvent);
    assert_at(&replay, ARMED_AT);
    assert!(replay.paused, "a seek pauses where it lands");
    assert!(last_said(&console).contains("armed: nothing moves"), "{}", last_said(&console));
    replay.key(&mut console, ReplayAction::NextEvent);
    assert_at(&replay, PLANNED_AT);
    for at in STAGES_AT {
        replay.key(&mut console, ReplayAction::NextStage);
        assert_at(&replay, at);
    }
    let view = console.replay.clone().expect("a replay view");
    assert_eq!(view.run.map(|r| (r.state, r.stage)), Some(("RUNNING".to_string(), 1)));
    assert_eq!(view.plan.map(|p| p.name.clone()), Some("short cut".to_string()));
    // The fault, with the pack's state and the commanded counts of that moment
    // (the script's sample at 20 s, index 20 s x its rate).
    replay.key(&mut console, ReplayAction::NextFault);
    assert_at(&replay, FAULT_AT);
    assert_eq!(console.pack.map(|t| t.state), Some(PackState::Fault));
    assert_eq!(console.commanded, synthetic::positions((FAULT_AT * RATE) as u64));
    assert!(last_said(&console).contains("fault or stop: the pack reports a fault"), "{}", last_said(&console));
    replay.key(&mut console, ReplayAction::NextFault);
    assert_at(&replay, STOP_AT);
    assert!(console.log.iter().any(|(_, m)| m == STOP_TEXT), "{:?}", console.log);
    assert_ne!(console.pack.map(|t| t.state), Some(PackState::Fault));
    replay.key(&mut console, ReplayAction::NextFault);
    assert_at(&replay, STOP_AT);
    assert_eq!(last_said(&console), "replay: no later fault or stop");
    // And back.
    replay.key(&mut console, ReplayAction::PreviousFault);
    assert_at(&replay, FAULT_AT);
    replay.key(&mut console, ReplayAction::PreviousStage);
    assert_at(&replay, STAGES_AT[1]);
    replay.key(&mut console, ReplayAction::PreviousEvent);
    assert_at(&replay, STAGES_AT[0]);
    // A second at a time, either way: the counts of the sample then.
    replay.key(&mut console, ReplayAction::StepBack);
    assert_at(&replay, STAGES_AT[0] - 1.0);
    assert_eq!(console.commanded, synthetic::positions(((STAGES_AT[0] - 1.0) * RATE) as u64));
    replay.key(&mut console, ReplayAction::StepForward);
    replay.key(&mut console, ReplayAction::StepForward);
    assert_at(&replay, STAGES_AT[0] + 1.0);
}

#[test]
fn a_seek_lands_where_playing_through_does() {
    let file = scripted("same");
    let (mut played, mut through) = opened(&file.0);
    let (mut sought, mut jumped) = opened(&file.0);
    while played.clock < 30.0 {
        played.advance(&mut through, 0.25);
    }
    sought.seek(&mut jumped, played.clock);
    assert_eq!(jumped.commanded, through.commanded);
    assert_eq!(jumped.pack.map(|t| t.motors), through.pack.map(|t| t.motors));
    assert_eq!(jumped.log, through.log);
    assert_eq!(jumped.armed(), through.armed());
    assert_eq!(jumped.replay.and_then(|r| r.run), through.replay.and_then(|r| r.run));
}

#[test]
fn it_plays_from_an_eighth_to_sixty_four_times_as_fast() {
    let file = scripted("speed");
    let (mut replay, mut console) = opened(&file.0);
    for _ in 0..20 {
        replay.key(&mut console, ReplayAction::Faster);
    }
    assert_eq!(replay.speed(), 64.0);
    assert!(replay.status().contains(" 64x"), "{}", replay.status());
    replay.advance(&mut console, 0.5);
    assert_at(&replay, 32.0);
    for _ in 0..20 {
        replay.key(&mut console, ReplayAction::Slower);
    }
    assert_eq!(replay.speed(), 0.125);
    assert!(replay.status().contains(" 1/8x"), "{}", replay.status());
    replay.advance(&mut console, 8.0);
    assert_at(&replay, 33.0);
}

#[test]
fn replays_help_lists_its_own_keys_at_80x24_and_200x60() {
    let file = scripted("help");
    let (mut replay, mut console) = opened(&file.0);
    replay.key(&mut console, ReplayAction::Help);
    for (w, h) in [(80, 24), (200, 60)] {
        let screen = screen(&replay, &mut console, w, h);
        let text = screen.join("\n");
        assert!(text.contains("replay keys, from keymap default (? closes)"), "{text}");
        for (keys, help) in [
            ("space esc r", "pause the replay, or go on"),
            ("right", "on to the next message, fault or stage start"),
            ("left", "back to the previous message, fault or stage start"),
            ("pgdn", "on to the next fault, stop or link loss"),
            ("down", "on to the next stage a run starts"),
            ("+ v", "replay faster (up to 64x)"),
            ("q", "quit the replay"),
        ] {
            let line = screen.iter().find(|l| l.contains(help)).unwrap_or_else(|| panic!("no {help:?}:\n{text}"));
            assert!(line.contains(&format!("{keys}  {help}")), "{line}");
        }
        // Not the console's keys: nothing is armed, jogged or loaded here.
        for action in [Action::Arm, Action::JogXPlus, Action::LoadPath, Action::GripperClose] {
            assert!(!text.contains(action.help()), "{:?} in replay's help:\n{text}", action);
        }
        assert!(!text.contains('~'), "a help line cut short:\n{text}");
    }
}

#[test]
fn replays_sequence_panel_shows_the_recorded_plan_at_80x24_and_200x60() {
    let file = scripted("plan");
    let (mut replay, mut console) = opened(&file.0);
    // Before the plan was loaded, the panel says so, and not how to load one.
    console.panel = Panel::Sequence;
    let before = screen(&replay, &mut console, 80, 24).join("\n");
    assert!(before.contains("no sequence loaded in the recording up to here"), "{before}");
    assert!(!before.contains("p loads one"), "{before}");
    replay.seek(&mut console, STAGES_AT[1] + 1.0);
    for (w, h) in [(80, 24), (200, 60)] {
        let screen = screen(&replay, &mut console, w, h);
        let text = screen.join("\n");
        assert!(text.contains("plan     short cut (short-cut.toml)"), "{text}");
        assert!(text.contains("preflight passed: 2 stages"), "{text}");
        // The run at the replay's clock: its state and its clock (a second into stage 2).
        let clock = STAGES_AT[1] + 1.0 - STAGES_AT[0];
        let state = screen.iter().find(|l| l.contains("state    RUNNING")).unwrap_or_else(|| panic!("{text}"));
        assert!(state.contains(&format!("{clock:.1} / ")), "{state}");
        assert!(text.contains("   1 approach (left arm)"), "{text}");
        assert!(text.contains(">  2 cut (left arm)"), "{text}");
        assert!(!text.contains("no sequence loaded"), "{text}");
    }
}

#[test]
fn a_recording_cut_short_or_damaged_replays_what_can_be_read_and_says_so() {
    let file = scripted("whole");
    let whole = std::fs::read(&file.0).expect("written");
    // Cut as a killed console leaves it.
    let cut = Temp::new("cut");
    std::fs::write(&cut.0, &whole[..whole.len() * 2 / 3]).expect("written");
    let (mut replay, mut console) = opened(&cut.0);
    replay.seek(&mut console, 1e9);
    assert!(replay.duration() > 10.0 && replay.duration() < SECONDS - 5.0, "{}", replay.duration());
    assert!(console.log.iter().any(|(_, m)| m.contains("ends mid-chunk")), "{:?}", console.log);
    // A chunk garbled in the middle of the file: skipped, the rest replayed.
    let mut garbled = whole.clone();
    let middle = garbled.len() / 2;
    for b in &mut garbled[middle..middle + 64] {
        *b ^= 0x5a;
    }
    let damaged = Temp::new("damaged");
    std::fs::write(&damaged.0, &garbled).expect("written");
    let (mut replay, mut console) = opened(&damaged.0);
    replay.seek(&mut console, 1e9);
    assert!(replay.duration() > SECONDS - 1.0, "{}", replay.duration());
    let said = console.log.iter().find(|(_, m)| m.contains("cannot be read")).expect("the damage told");
    assert!(said.1.starts_with("the chunk at byte ") && said.1.ends_with(": skipped"), "{}", said.1);
    // Not a recording at all, and a recording with nothing in it: refused in words.
    let other = Temp::new("other");
    std::fs::write(&other.0, b"name = \"not a recording\"\n").expect("written");
    let error = Replay::open(&other.0).expect_err("refused").to_string();
    assert!(error.contains("is not an MCAP recording (no MCAP magic at its start)"), "{error}");
    let empty = Temp::new("empty");
    std::fs::write(&empty.0, &whole[..8]).expect("written");
    let error = Replay::open(&empty.0).expect_err("refused").to_string();
    assert!(error.contains("holds no complete chunk"), "{error}");
}
