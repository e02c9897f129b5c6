//! One full redraw of the console, as the terminal loop does it every frame
//! (draw every panel from a snapshot, into ratatui's TestBackend, so the
//! terminal's own speed is not measured), and what publishing a snapshot costs
//! the controller (copy the console into an `Arc`, hand it to the watch).

use criterion::{Criterion, criterion_group, criterion_main};
use ratatui::Terminal;
use ratatui::backend::TestBackend;
use std::hint::black_box;
use tendon::console::action::Action;
use tendon::console::keymap::Keymap;
use tendon::console::state::{Console, Effect};
use tendon::console::view::{Theme, draw};
use tendon::link::protocol::{Frame, Message};
use tendon::link::session::ConsoleSession;
use tendon::pack::{Pack, PackConfig};
use tendon::profile::Profile;

/// Deliver the console's effects: commands to the pack (acknowledged back),
/// jobs worked out at once.
fn apply(console: &mut Console, pack: &mut Pack, session: &mut ConsoleSession, effects: Vec<Effect>, t: f64) {
    let mut effects: std::collections::VecDeque<Effect> = effects.into();
    while let Some(e) = effects.pop_front() {
        match e {
            Effect::Send(message) => {
                let Some(frame) = session.frame(message) else { continue };
                console.sent(&frame.message, frame.sequence);
                if let Some(Frame { message: Message::Ack { sequence, command, reply }, .. }) =
                    pack.handle(frame, None, t)
                {
                    console.acknowledged(sequence, command, reply);
                }
            }
            Effect::Solve(job) => effects.extend(console.solved(job.run())),
            Effect::Load(_) | Effect::Quit => {}
        }
    }
}

/// The 1 kHz loop for `seconds`.
fn run(console: &mut Console, pack: &mut Pack, session: &mut ConsoleSession, t: &mut f64, seconds: f64) {
    let end = *t + seconds;
    while *t < end {
        *t += 0.001;
        let s = console.setpoint(0.001);
        let mut messages = vec![Effect::Send(Message::Setpoint(s))];
        messages.extend(console.take_outgoing().into_iter().map(Effect::Send));
        apply(console, pack, session, messages, *t);
        pack.step(*t);
        if let Message::Telemetry(telemetry) = pack.telemetry().message {
            console.telemetry(*telemetry);
        }
    }
}

/// A console whose left arm has been jogged to a bent shape, with telemetry,
/// its pack, and their session.
fn busy_console() -> (Console, Pack, ConsoleSession) {
    let profile = Profile::builtin().expect("valid");
    let mut pack = Pack::new(PackConfig::from_profile(&profile));
    let mut console = Console::new(profile);
    let mut session = ConsoleSession::default();
    assert!(pack.welcome(&mut session, None, 0.0), "the pack welcomes the console");
    let mut t = 0.0;
    run(&mut console, &mut pack, &mut session, &mut t, 0.01);
    let effects = console.act(Action::Arm);
    apply(&mut console, &mut pack, &mut session, effects, t);
    run(&mut console, &mut pack, &mut session, &mut t, 0.01);
    for _ in 0..3 {
        for action in [Action::JogZMinus, Action::JogXPlus] {
            let effects = console.act(action);
            apply(&mut console, &mut pack, &mut session, effects, t);
        }
    }
    run(&mut console, &mut pack, &mut session, &mut t, 2.0);
    (console, pack, session)
}

/// The same console with the shipped case study loaded and half a minute into its run.
fn running_console() -> Console {
    let (mut console, mut pack, mut session) = busy_console();
    let mut t = 3.0;
    let effects = console.act(Action::Home);
    apply(&mut console, &mut pack, &mut session, effects, t);
    run(&mut console, &mut pack, &mut session, &mut t, 5.0);
    let text = include_str!("../profiles/paths/sample-removal.toml");
    let plan_sequence = tendon::path::Sequence::from_toml(text, "sample-removal.toml").expect("reads");
    let start = console.start_shapes();
    let plan = tendon::path::Planner::new(&console.profile).plan_from(&plan_sequence, &start);
    console.loaded("sample-removal.toml".into(), Ok((plan_sequence, plan)), start);
    let effects = console.act(Action::RunPause);
    apply(&mut console, &mut pack, &mut session, effects, t);
    run(&mut console, &mut pack, &mut session, &mut t, 30.0);
    assert_eq!(console.sequence.as_ref().map(|r| r.state.name()), Some("RUNNING"), "{:?}", console.log);
    console
}

fn redraw(c: &mut Criterion) {
    let running = running_console();
    let keymap = Keymap::builtin().expect("valid");
    let theme = Theme { color: true };
    let mut terminal = Terminal::new(TestBackend::new(200, 60)).expect("terminal");
    c.bench_function("console redraw 200x60, a sequence running", |b| {
        b.iter(|| {
            terminal.draw(|f| draw(f, black_box(&running), &keymap, &theme)).expect("drawn");
        })
    });
    let (console, _, _) = busy_console();
    for (w, h) in [(200u16, 60u16), (80, 24)] {
        let mut terminal = Terminal::new(TestBackend::new(w, h)).expect("terminal");
        c.bench_function(&format!("console redraw {w}x{h}"), |b| {
            b.iter(|| {
                terminal.draw(|f| draw(f, black_box(&console), &keymap, &theme)).expect("drawn");
            })
        });
    }
}

/// What the controller pays, 5 to 20 times a second, to publish what the
/// terminal draws: a copy of the console (log, plan handles, trail) in an Arc.
fn snapshot(c: &mut Criterion) {
    let running = running_console();
    let (tx, _rx) = tokio::sync::watch::channel(std::sync::Arc::new(running.clone()));
    c.bench_function("snapshot publish, a sequence running", |b| {
        b.iter(|| {
            tx.send_replace(std::sync::Arc::new(black_box(&running).clone()));
        })
    });
}

criterion_group!(benches, redraw, snapshot);
criterion_main!(benches);
