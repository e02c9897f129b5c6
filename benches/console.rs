//! One full redraw of the console, as the terminal loop does it every frame:
//! fit the measured shapes, copy the state, draw every panel (into ratatui's
//! TestBackend, so the terminal's own speed is not measured).

use criterion::{Criterion, criterion_group, criterion_main};
use ratatui::Terminal;
use ratatui::backend::TestBackend;
use std::hint::black_box;
use tendon::console::action::Action;
use tendon::console::keymap::Keymap;
use tendon::console::state::Console;
use tendon::console::view::{Theme, draw};
use tendon::link::protocol::{Frame, Message};
use tendon::mock::{Pack, PackConfig};
use tendon::profile::Profile;

/// A console whose left arm has been jogged to a bent shape, with telemetry.
fn busy_console() -> Console {
    let profile = Profile::builtin().expect("valid");
    let mut pack = Pack::new(PackConfig::from_profile(&profile));
    let mut console = Console::new(profile);
    let mut sequence = 0;
    let mut send = |pack: &mut Pack, message: Message, t: f64| {
        sequence += 1;
        let _ = pack.handle(Frame { sequence, message }, t);
    };
    for m in console.act(Action::Arm) {
        if let tendon::console::state::Effect::Send(m) = m {
            send(&mut pack, m, 0.0);
        }
    }
    for _ in 0..3 {
        console.act(Action::JogZMinus);
        console.act(Action::JogXPlus);
    }
    let mut t = 0.0;
    for _ in 0..1000 {
        t += 0.001;
        let s = console.setpoint(0.001);
        send(&mut pack, Message::Setpoint(s), t);
        pack.step(t);
        if let Message::Telemetry(telemetry) = pack.telemetry().message {
            console.telemetry(*telemetry);
        }
    }
    console
}

/// The same console with the shipped case study loaded and half a minute into its run.
fn running_console() -> Console {
    let mut console = busy_console();
    let text = include_str!("../profiles/paths/sample-removal.toml");
    let sequence = tendon::path::Sequence::from_toml(text, "sample-removal.toml").expect("reads");
    console.act(Action::Home);
    for _ in 0..5000 {
        console.setpoint(0.001);
    }
    let start = console.start_shapes();
    let plan = tendon::path::Planner::new(&console.profile).plan_from(&sequence, &start);
    console.loaded("sample-removal.toml".into(), Ok((sequence, plan)), start);
    console.act(Action::RunPause);
    for i in 0..30_000 {
        console.setpoint(0.001);
        if i % 50 == 0 {
            console.refresh_measured();
        }
    }
    console
}

fn redraw(c: &mut Criterion) {
    let mut running = running_console();
    let keymap = Keymap::builtin().expect("valid");
    let theme = Theme { color: true };
    let mut terminal = Terminal::new(TestBackend::new(200, 60)).expect("terminal");
    c.bench_function("console redraw 200x60, a sequence running", |b| {
        b.iter(|| {
            running.refresh_measured();
            let snapshot = running.clone();
            terminal.draw(|f| draw(f, black_box(&snapshot), &keymap, &theme)).expect("drawn");
        })
    });
    let mut console = busy_console();
    let keymap = Keymap::builtin().expect("valid");
    let theme = Theme { color: true };
    for (w, h) in [(200u16, 60u16), (80, 24)] {
        let mut terminal = Terminal::new(TestBackend::new(w, h)).expect("terminal");
        c.bench_function(&format!("console redraw {w}x{h}"), |b| {
            b.iter(|| {
                console.refresh_measured();
                let snapshot = console.clone();
                terminal.draw(|f| draw(f, black_box(&snapshot), &keymap, &theme)).expect("drawn");
            })
        });
    }
}

criterion_group!(benches, redraw);
criterion_main!(benches);
