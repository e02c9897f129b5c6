//! The screens, rendered into `ratatui`'s `TestBackend` from a console driven by
//! the mock pack, checked for what an operator looks for: the tip coordinates, a
//! cable's length, a fault marker, why a step was refused, the keys.

mod common;
use common::Rig;
use common::screen::{COLOR, buffer, line_with, lines, screen};
use ratatui::style::{Color, Modifier};
use tendon::console::action::Action;
use tendon::console::keymap::Keymap;
use tendon::console::state::Panel;
use tendon::console::view::{FULL_SIZE, MIN_SIZE, Theme};
use tendon::link::protocol::errors;

/// An armed console whose left arm has been jogged to a bent shape and settled.
fn bent() -> Rig {
    let mut rig = Rig::armed();
    rig.bend(3);
    rig.run(1.0);
    rig
}

#[test]
fn the_overview_shows_target_and_measured_tip_in_80x24() {
    let mut rig = bent();
    let screen = screen(&mut rig, 80, 24);
    let target = rig.console.arms[0].target.position;
    let row = line_with(&screen, "target");
    for value in [target.x, target.y, target.z] {
        assert!(row.contains(&format!("{value:.2}")), "{row}");
    }
    // The measured tip follows the target within the mock's tracking.
    let measured = line_with(&screen, "measured");
    let z: f64 = measured.split_whitespace().nth(3).and_then(|v| v.parse().ok()).expect("a z value");
    assert!((z - target.z).abs() < 0.5, "{measured}");
    assert!(screen[0].contains("ARMED") && screen[0].contains("left arm"), "{}", screen[0]);
    assert!(line_with(&screen, "middle").contains("deg"));
}

#[test]
fn the_cable_panel_shows_each_cables_commanded_and_measured_length() {
    let mut rig = bent();
    rig.console.panel = Panel::Cables;
    let screen = screen(&mut rig, 80, 24);
    let commanded = rig.console.commanded_lengths(0).expect("lengths");
    let measured = rig.console.measured_lengths(0).expect("telemetry");
    let row = line_with(&screen, "left middle 3");
    assert!(row.contains(&format!("{:.2}", commanded[5])), "{row}");
    assert!(row.contains(&format!("{:.2}", measured[5])), "{row}");
    assert!(row.contains('%'));
}

#[test]
fn a_faulted_motor_stands_out_with_and_without_colour() {
    let mut rig = bent();
    rig.pack.inject(4, errors::OVER_TEMPERATURE);
    rig.run(0.05);
    rig.console.panel = Panel::Motors;
    let keymap = Keymap::builtin().expect("valid");
    for theme in [COLOR, Theme { color: false }] {
        let buffer = buffer(&mut rig, &keymap, 80, 24, theme);
        let screen = lines(&buffer);
        let row = screen.iter().position(|l| l.contains("left middle 2")).expect("motor 5's row");
        assert!(screen[row].starts_with('X') && screen[row].contains("FAULT") && screen[row].contains("TEMP"));
        let cell = &buffer[(8, row as u16)];
        if theme.color {
            assert_eq!(cell.fg, Color::Red);
        } else {
            assert!(cell.modifier.contains(Modifier::REVERSED), "without colour a fault is reversed");
        }
        assert!(screen[0].contains("FAULT"), "{}", screen[0]);
        let healthy = screen.iter().position(|l| l.contains("left middle 1")).expect("motor 4's row");
        assert!(!screen[healthy].starts_with('X') && !screen[healthy].starts_with('!'));
    }
}

#[test]
fn without_colour_nothing_is_coloured() {
    let mut rig = bent();
    let keymap = Keymap::builtin().expect("valid");
    for (w, h) in [(80, 24), (200, 60)] {
        let buffer = buffer(&mut rig, &keymap, w, h, Theme { color: false });
        assert!(buffer.content.iter().all(|c| c.fg == Color::Reset && c.bg == Color::Reset), "{w}x{h}");
    }
}

#[test]
fn a_refused_step_says_why_on_the_bottom_line() {
    let mut rig = Rig::armed();
    rig.act(Action::JogZPlus);
    let screen = screen(&mut rig, 80, 24);
    // The bottom line wraps a long answer onto the last rows, whole.
    let bottom = screen[20..].join(" ").split_whitespace().collect::<Vec<_>>().join(" ");
    assert!(bottom.contains("step refused: target out of reach"), "{bottom}");
    assert!(bottom.contains("from here a 1 mm step can go"), "it says which way it can go: {bottom}");
    assert!(screen.iter().any(|l| l.starts_with("[space: STOP]")), "the stop key is always on screen");
}

#[test]
fn the_big_screen_shows_every_panel_at_once() {
    let mut rig = Rig::armed();
    rig.act(Action::JogZPlus);
    rig.bend(3);
    rig.run(1.0);
    let screen = screen(&mut rig, 200, 60);
    for title in ["arms: side x-z", "left tip", "link", "cables:", "motors (counts)", "messages"] {
        line_with(&screen, title);
    }
    line_with(&screen, "right tip 3");
    line_with(&screen, "spindle");
    line_with(&screen, "step refused");
    assert!(line_with(&screen, "target").contains(&format!("{:.2}", rig.console.arms[0].target.position.z)));
}

#[test]
fn every_size_draws_without_panic_and_tiny_ones_say_so() {
    let mut rig = bent();
    rig.console.help = true;
    let keymap = Keymap::builtin().expect("valid");
    for w in (1..=210).step_by(7) {
        for h in (1..=64).step_by(3) {
            for panel in Panel::ALL {
                rig.console.panel = panel;
                let screen = lines(&buffer(&mut rig, &keymap, w, h, COLOR));
                if w < MIN_SIZE.0 || h < MIN_SIZE.1 {
                    let text = screen.concat();
                    assert!(w < 20 || h < 3 || text.contains("too small"), "{w}x{h}: {text}");
                }
            }
        }
    }
    // At the full size every panel shows; a column less and they fold.
    rig.console.help = false;
    rig.console.panel = Panel::Overview;
    let full = lines(&buffer(&mut rig, &keymap, FULL_SIZE.0, FULL_SIZE.1, COLOR)).concat();
    assert!(full.contains("motors (counts)") && full.contains("cables:") && full.contains("left tip"));
    let folded = lines(&buffer(&mut rig, &keymap, FULL_SIZE.0 - 1, FULL_SIZE.1, COLOR)).concat();
    assert!(!folded.contains("motors (counts)") && folded.contains("left tip"));
}

#[test]
fn help_lists_the_active_keymaps_keys_and_the_log_file() {
    let mut rig = Rig::new();
    rig.console.help = true;
    rig.console.log_path = Some("/var/tmp/tendon.log".into());
    let vi = Keymap::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/keymaps/vi.toml"))).expect("vi");
    rig.console.use_keymap(&vi);
    let screen = lines(&buffer(&mut rig, &vi, 80, 24, COLOR));
    assert!(screen[23].contains("arm the pack (shift-a)"), "messages name the active keymap's keys: {}", screen[23]);
    assert_eq!(rig.console.key(Action::Disarm), "ctrl-d", "the console names vi's keys");
    assert!(line_with(&screen, "move the tool -x").contains(" h "), "vi moves -x with h");
    line_with(&screen, "keys: vi");
    line_with(&screen, "/var/tmp/tendon.log");
    // Every action is listed.
    for action in Action::ALL {
        line_with(&screen, &action.help()[..action.help().len().min(20)]);
    }
    insta::assert_snapshot!("help_vi_80x24", screen.join("\n"));
}

#[test]
fn cable_panel_snapshot() {
    let mut rig = bent();
    rig.console.panel = Panel::Cables;
    insta::assert_snapshot!("cables_80x24", screen(&mut rig, 80, 24).join("\n"));
}

#[test]
fn a_running_sequence_shows_its_stage_progress_and_tracking() {
    let mut rig = Rig::armed();
    let text = include_str!("../profiles/paths/sample-removal.toml");
    let sequence = tendon::path::Sequence::from_toml(text, "sample-removal.toml").expect("reads");
    let start = rig.console.start_shapes();
    let plan = tendon::path::Planner::new(&rig.console.profile).plan_from(&sequence, &start);
    rig.console.loaded("profiles/paths/sample-removal.toml".into(), Ok((sequence, plan)), start);
    rig.act(Action::RunPause);
    for _ in 0..100 {
        rig.run(0.05);
        rig.console.refresh_measured();
    }
    let big = screen(&mut rig, 200, 60);
    assert!(line_with(&big, "sequence RUNNING").starts_with("[* ARMED]"));
    line_with(&big, "preflight passed: 10 waypoints");
    assert!(line_with(&big, "stage    ").contains("of 11: approach (right arm)"), "{}", big.join("\n"));
    line_with(&big, "measured vs planned tip: now");
    rig.console.panel = Panel::Sequence;
    let small = screen(&mut rig, 80, 24);
    line_with(&small, "sequence (next: cables)");
    line_with(&small, "r run/pause");
    // The file prompt, once the run has slowed to its pause (a load is
    // refused while it is still slowing).
    rig.act(Action::RunPause);
    for _ in 0..100 {
        if rig.console.sequence.as_ref().is_some_and(|r| r.state != tendon::console::sequence::RunState::Running) {
            break;
        }
        rig.run(0.05);
    }
    // The paused run would be dropped: the prompt opens at the second press.
    rig.act(Action::LoadPath);
    assert!(rig.console.prompt.is_none());
    line_with(&screen(&mut rig, 80, 24), "CONFIRM: press p again (3 s) to load another sequence");
    rig.act(Action::LoadPath);
    let prompt = screen(&mut rig, 80, 24);
    assert!(line_with(&prompt, "load a sequence").contains("esc cancels and stops"));
}

#[test]
fn the_link_panel_says_where_the_live_view_listens_and_when_it_fell_behind_at_80x24() {
    use tendon::viewer::live::ViewerView;
    let mut rig = bent();
    rig.console.panel = Panel::Link;
    assert!(line_with(&screen(&mut rig, 80, 24), "view ").contains("view     off"));
    rig.console.viewer = Some(ViewerView { address: None, viewers: 0, skipped: 0 });
    assert!(line_with(&screen(&mut rig, 80, 24), "view ").contains("recorded only (live: --foxglove)"));
    let live = ViewerView { address: Some("127.0.0.1:8765".into()), viewers: 1, skipped: 0 };
    rig.console.viewer = Some(live.clone());
    assert!(line_with(&screen(&mut rig, 80, 24), "view ").contains("live on 127.0.0.1:8765, 1 viewer"));
    rig.console.viewer = Some(ViewerView { viewers: 2, skipped: 7, ..live });
    let screen = screen(&mut rig, 80, 24);
    // Whole, wrapped if it must be: the count and what it means.
    let text = screen.join(" ").split_whitespace().collect::<Vec<_>>().join(" ");
    assert!(text.contains("live on 127.0.0.1:8765, 2 viewers; 7 samples SKIPPED (viewer thread behind)"), "{text}");
}
