//! A console wired to an in-process mock pack, stepped by hand at 1 kHz: the
//! rig the console's state and screen tests share.
#![allow(dead_code)] // each test file uses its own part of the rig

pub mod live;
pub mod screen;
pub mod synthetic;

use tendon::console::action::Action;
use tendon::console::state::{Console, Effect};
use tendon::link::protocol::{Frame, Message, Setpoint, Telemetry};
use tendon::link::session::ConsoleSession;
use tendon::pack::{Pack, PackConfig};
use tendon::profile::Profile;

pub struct Rig {
    pub console: Console,
    pub pack: Pack,
    /// Every setpoint sent, in order (cleared by the tests that read it).
    pub wire: Vec<Setpoint>,
    /// Commands are lost on the way to the pack (setpoints still arrive).
    pub drop_commands: bool,
    session: ConsoleSession,
    t: f64,
}

impl Rig {
    pub fn new() -> Rig {
        Rig::with(Profile::builtin().expect("valid"))
    }

    pub fn with(profile: Profile) -> Rig {
        let mut pack = Pack::new(PackConfig::from_profile(&profile));
        let mut session = ConsoleSession::default();
        assert!(pack.welcome(&mut session, None, 0.0), "the pack welcomes the rig's console");
        Rig { console: Console::new(profile), pack, wire: Vec::new(), drop_commands: false, session, t: 0.0 }
    }

    /// A frame to the pack; its acknowledgement back to the console.
    pub fn send(&mut self, message: Message) {
        if self.drop_commands && matches!(message, Message::Command { .. }) {
            return;
        }
        let Some(frame) = self.session.frame(message) else { return };
        self.console.sent(&frame.message, frame.sequence);
        if let Some(Frame { message: Message::Ack { sequence, command, reply }, .. }) =
            self.pack.handle(frame, None, self.t)
        {
            self.console.acknowledged(sequence, command, reply);
        }
    }

    /// An operator action, its effects delivered to the pack; jobs are worked
    /// out at once (as if the solver took no time). Returns the messages sent.
    pub fn act(&mut self, action: Action) -> Vec<Message> {
        let effects = self.console.act(action);
        self.apply(effects)
    }

    pub fn apply(&mut self, effects: Vec<Effect>) -> Vec<Message> {
        let mut sent = Vec::new();
        let mut effects: std::collections::VecDeque<Effect> = effects.into();
        while let Some(e) = effects.pop_front() {
            match e {
                Effect::Send(m) => {
                    sent.push(m.clone());
                    self.send(m);
                }
                Effect::Solve(job) => effects.extend(self.console.solved(job.run())),
                Effect::Load(_) | Effect::Quit => {}
            }
        }
        sent
    }

    /// Run the 1 kHz loop: setpoint out, pack steps, telemetry back.
    pub fn run(&mut self, seconds: f64) {
        let end = self.t + seconds;
        while self.t < end {
            self.t += 0.001;
            let s = self.console.setpoint(0.001);
            self.wire.push(s);
            self.send(Message::Setpoint(s));
            for m in self.console.take_outgoing() {
                self.send(m);
            }
            self.pack.step(self.t);
            if let Message::Telemetry(t) = self.pack.telemetry().message {
                self.console.telemetry(*t);
            }
        }
    }

    /// `seconds` of a cut link: the console's setpoints never arrive and no
    /// telemetry comes back, while both go on running.
    pub fn silence(&mut self, seconds: f64) {
        let end = self.t + seconds;
        while self.t < end {
            self.t += 0.001;
            let _ = self.console.setpoint(0.001);
            let _ = self.console.take_outgoing();
            self.pack.step(self.t);
        }
    }

    /// The pack restarts: a new simulation, its motors where its encoders
    /// now count from (zero), idle.
    pub fn restart_pack(&mut self) {
        let profile = (*self.console.profile).clone();
        self.pack = Pack::new(PackConfig::from_profile(&profile));
        self.pack.step(self.t);
        // The console's hello after the silence: a new session.
        self.session = ConsoleSession::default();
        assert!(self.pack.welcome(&mut self.session, None, self.t), "the restarted pack welcomes the console");
    }

    /// Plan the sequence `text` (TOML) from where the arms are, and load it.
    pub fn load_sequence(&mut self, text: &str, name: &str) {
        let sequence = tendon::path::Sequence::from_toml(text, name).expect("reads");
        let start = self.console.start_shapes();
        let plan = tendon::path::Planner::new(&self.console.profile).plan_from(&sequence, &start);
        self.console.loaded(name.into(), Ok((sequence, plan)), start);
    }

    /// A rig whose pack has been armed and has run for 10 ms.
    pub fn armed() -> Rig {
        let mut rig = Rig::new();
        rig.run(0.005);
        rig.act(Action::Arm);
        rig.run(0.01);
        rig
    }

    /// Bend the left arm: `steps` 5 mm steps each in -z and +x.
    pub fn bend(&mut self, steps: usize) {
        self.act(Action::StepLarger);
        for _ in 0..steps {
            self.act(Action::JogZMinus);
            self.act(Action::JogXPlus);
        }
    }

    pub fn measured(&self) -> Telemetry {
        self.console.pack.expect("telemetry")
    }
}

/// The most a motor's commanded count may change over `seconds`: its speed
/// limit (the profile's mm/s through the drum: counts_per_rev / (2 pi r) per mm),
/// and one count, since each of the two ends is rounded to the nearest count.
pub fn most_counts(m: &tendon::profile::Motor, seconds: f64) -> f64 {
    let counts_per_mm = f64::from(m.counts_per_rev) / (std::f64::consts::TAU * m.drum_radius);
    m.speed_limit * counts_per_mm * seconds + 1.0
}

/// The first pair of motion-enabled setpoints, `window` ticks of 1 ms apart
/// (every tick between them enabled too), whose motor moved further than its
/// speed limit allows: (motor id, counts moved, most allowed).
pub fn overspeed(profile: &Profile, wire: &[Setpoint], window: usize) -> Option<(u8, i64, f64)> {
    use tendon::link::protocol::MOTION_ENABLED;
    for run in wire.split(|s| s.flags & MOTION_ENABLED == 0) {
        for pair in run.windows(window + 1) {
            let (a, b) = (&pair[0], &pair[window]);
            for m in &profile.motors {
                let i = usize::from(m.id) - 1;
                let moved = i64::from(b.positions[i]) - i64::from(a.positions[i]);
                let most = most_counts(m, window as f64 * 0.001);
                if moved.abs() as f64 > most {
                    return Some((m.id, moved, most));
                }
            }
        }
    }
    None
}
