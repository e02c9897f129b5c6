//! A console wired to an in-process mock pack, stepped by hand at 1 kHz: the
//! rig the console's state and screen tests share.
#![allow(dead_code)] // each test file uses its own part of the rig

pub mod live;

use tendon::console::action::Action;
use tendon::console::state::{Console, Effect};
use tendon::link::protocol::{Frame, Message, Telemetry};
use tendon::mock::{Pack, PackConfig};
use tendon::profile::Profile;

pub struct Rig {
    pub console: Console,
    pub pack: Pack,
    sequence: u32,
    t: f64,
}

impl Rig {
    pub fn new() -> Rig {
        let profile = Profile::builtin().expect("valid");
        let pack = Pack::new(PackConfig::from_profile(&profile));
        Rig { console: Console::new(profile), pack, sequence: 0, t: 0.0 }
    }

    pub fn send(&mut self, message: Message) {
        self.sequence += 1;
        let _ = self.pack.handle(Frame { sequence: self.sequence, message }, self.t);
    }

    /// An operator action, its effects delivered to the pack.
    pub fn act(&mut self, action: Action) -> Vec<Effect> {
        let effects = self.console.act(action);
        for e in &effects {
            if let Effect::Send(m) = e {
                self.send(m.clone());
            }
        }
        effects
    }

    /// Run the 1 kHz loop: setpoint out, pack steps, telemetry back.
    pub fn run(&mut self, seconds: f64) {
        let end = self.t + seconds;
        while self.t < end {
            self.t += 0.001;
            let s = self.console.setpoint(0.001);
            self.send(Message::Setpoint(s));
            self.pack.step(self.t);
            if let Message::Telemetry(t) = self.pack.telemetry().message {
                self.console.telemetry(*t);
            }
        }
    }

    /// A rig whose pack has been armed and has run for 10 ms.
    pub fn armed() -> Rig {
        let mut rig = Rig::new();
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

/// The most a motor may move in one 1 ms setpoint, counts.
pub fn per_ms(m: &tendon::profile::Motor) -> f64 {
    (m.speed_limit * m.counts_per_mm().abs() * 0.001).max(1.0)
}
