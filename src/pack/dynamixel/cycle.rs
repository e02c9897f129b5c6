//! The bus's own thread: it owns the serial port and runs the cycle as fast
//! as the bus allows: goals by one sync write, then every servo's read block
//! by one sync read. What the pack asks for (`Orders`) and what the bus saw
//! (`Seen`) pass through one mutex, held only to copy them.

use super::servos::{Interpolator, READ_FROM, READ_LENGTH, Reading, Servos, hardware_names, motor_errors};
use crate::dynamixel::table::{
    BUS_WATCHDOG, DRIVE_MODE, EXTENDED_POSITION, GOAL_POSITION, GOAL_VELOCITY, HARDWARE_ERROR_STATUS, Item,
    OPERATING_MODE, PROFILE_ACCELERATION, PROFILE_VELOCITY, RETURN_DELAY_TIME, TORQUE_ENABLE, VELOCITY,
};
use crate::link::protocol::{MOTORS, errors};
use dynamixel2::instructions::SyncWriteData;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// What the pack wants of the bus.
#[derive(Debug, Clone, Default)]
pub struct Orders {
    /// Torque on the winches and the spindle.
    pub torque: bool,
    /// Raised by each arming: the goals start where the servos are.
    pub arming: u64,
    /// The latest targets, servo counts, and a count raised by each.
    pub targets: [f64; MOTORS],
    pub target_count: u64,
    /// Raised by each hold or quick-stop: brake to rest from where they are.
    pub brake: u64,
    /// Raised by each clear fault: reboot the servos with a hardware error
    /// and check every servo again.
    pub clear: u64,
    pub spindle_rpm: f64,
    pub quit: bool,
    /// The pack's time at its last step: when it stops changing the pack has
    /// stopped, and so must the servos.
    pub stepped: f64,
}

/// What the bus saw in its last cycle.
#[derive(Debug, Clone, Default)]
pub struct Seen {
    /// Each motor's read block (index = motor id - 1); `None` if it did not answer.
    pub readings: [Option<Reading>; MOTORS],
    /// The fault bits each motor shows now (hardware errors, no answer).
    pub present: [u16; MOTORS],
    /// The goal each winch was last sent, servo counts.
    pub goals: [f64; MOTORS],
    pub spindle: Option<Reading>,
    /// Why it must not arm (servos not all found and set as the profile says).
    pub not_ready: Option<String>,
    /// The `clear` order last carried out.
    pub cleared: u64,
    /// Turns recovered after a reboot, per motor (servo counts added).
    pub recovered: [i32; MOTORS],
}

pub struct Shared {
    pub orders: Orders,
    pub seen: Seen,
}

pub type Port = dynamixel2::Bus<Vec<u8>, Vec<u8>>;

/// A servo's id, its motor (none: the spindle), what it is set to, and the
/// model number and name it must answer with.
type Settings = (u8, Option<usize>, Vec<(Item, u32)>, u16, &'static str);
/// A sync read's answer: the id, the alert bit and the block, or why not.
type Answer = (u8, Result<(bool, Reading), String>);

/// How long a servo takes to come back after a reboot, s (the manual does not
/// give it; X-series servos answer again within about half a second).
const REBOOT_WAIT: Duration = Duration::from_millis(600);
/// The pack steps every millisecond; after this long without a step the
/// thread takes the torque off (the servos' own bus watchdog covers the
/// thread itself).
const PACK_SILENT: Duration = Duration::from_millis(100);
/// How long past its wire time a sync read's statuses may take to come: a
/// cycle with a silent servo lasts this much longer (within the servos' own
/// 100 ms watchdog), and a loaded machine's scheduling is not a fault.
const READ_SLACK: Duration = Duration::from_millis(50);
/// How often servos that did not answer their check are tried again.
const RETRY_CHECK: Duration = Duration::from_secs(1);

pub struct Cycle {
    port: Port,
    /// A second handle on the port, for reading statuses with our decoder.
    reader: dynamixel2::serial2::SerialPort,
    servos: Servos,
    shared: Arc<Mutex<Shared>>,
    clock: Instant,
    checked: bool,
    last_check: Option<Instant>,
    torque: bool,
    interpolator: Interpolator,
    orders: Orders,
    seen: Seen,
    /// The spindle goal last written, servo velocity units.
    spindle_goal: Option<i32>,
    /// When the pack's step stamp last changed.
    pack_seen: Instant,
    /// Servos the last check refused (shown as bus until a check passes).
    unchecked: [bool; MOTORS],
}

impl Cycle {
    pub fn new(
        port: Port,
        reader: dynamixel2::serial2::SerialPort,
        servos: Servos,
        shared: Arc<Mutex<Shared>>,
    ) -> Self {
        let orders = shared.lock().map(|s| s.orders.clone()).unwrap_or_default();
        Cycle {
            port,
            reader,
            servos,
            shared,
            clock: Instant::now(),
            checked: false,
            last_check: None,
            torque: false,
            interpolator: Interpolator::at([0.0; MOTORS]),
            orders,
            seen: Seen { not_ready: Some("the servos have not been checked yet".into()), ..Seen::default() },
            spindle_goal: None,
            pack_seen: Instant::now(),
            unchecked: [false; MOTORS],
        }
    }

    fn now(&self) -> f64 {
        self.clock.elapsed().as_secs_f64()
    }

    /// Cycle until told to quit; the torque goes off on the way out.
    pub fn run(mut self) {
        loop {
            let Ok(orders) = self.shared.lock().map(|s| s.orders.clone()) else { break };
            if orders.quit {
                break;
            }
            self.once(orders);
            if let Ok(mut s) = self.shared.lock() {
                s.seen = self.seen.clone();
            }
            if !self.checked {
                // Nothing to cycle yet: do not spin on a bus that is not there.
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        self.torque_off();
    }

    fn once(&mut self, orders: Orders) {
        let last = std::mem::replace(&mut self.orders, orders);
        if self.orders.stepped != last.stepped {
            self.pack_seen = Instant::now();
        } else if self.pack_seen.elapsed() > PACK_SILENT && self.orders.torque {
            // The pack has stopped stepping: it must not hold the torque on.
            if self.torque {
                tracing::error!("dynamixel: the pack stopped stepping; torque off");
            }
            self.orders.torque = false;
        }
        if self.orders.clear != last.clear {
            self.clear();
        }
        if !self.checked && self.last_check.is_none_or(|t| t.elapsed() >= RETRY_CHECK) {
            self.last_check = Some(Instant::now());
            match self.check() {
                Ok(()) => {
                    self.checked = true;
                    self.seen.not_ready = None;
                    tracing::info!("dynamixel: every servo found and set as the profile says");
                }
                Err(why) => {
                    tracing::warn!("dynamixel: {why}");
                    self.seen.not_ready = Some(why);
                }
            }
        }
        self.read();
        self.torque_to(self.orders.torque && self.checked, last.arming != self.orders.arming);
        if self.torque {
            let now = self.now();
            if self.orders.brake != last.brake {
                self.brake();
            } else if self.orders.target_count != last.target_count {
                self.interpolator.target(self.orders.targets, now);
            }
            self.write_goals(now);
        }
    }

    /// Ping every servo for its model, then set (torque off) and read back
    /// what the profile asks: operating mode, velocity-based profile, return
    /// delay, profile velocity and acceleration, bus watchdog.
    fn check(&mut self) -> Result<(), String> {
        let mut problems = Vec::new();
        self.unchecked = [false; MOTORS];
        let winches: Vec<_> = self
            .servos
            .winches
            .iter()
            .map(|w| (w.index, w.id, w.model, w.profile_velocity, w.profile_acceleration))
            .collect();
        let spindle = self.servos.spindle.as_ref().map(|s| (s.id, s.model, s.profile_acceleration));
        let mut settings: Vec<Settings> = winches
            .iter()
            .map(|&(index, id, model, v, a)| {
                let items = vec![
                    (OPERATING_MODE, u32::from(EXTENDED_POSITION)),
                    (PROFILE_VELOCITY, v),
                    (PROFILE_ACCELERATION, a),
                ];
                (id, Some(index), items, model.number, model.name)
            })
            .collect();
        if let Some((id, model, a)) = spindle {
            settings.push((
                id,
                None,
                vec![(OPERATING_MODE, u32::from(VELOCITY)), (PROFILE_ACCELERATION, a)],
                model.number,
                model.name,
            ));
        }
        let (delay, watchdog) = (u32::from(self.servos.return_delay), u32::from(self.servos.bus_watchdog));
        for (id, index, mut items, number, name) in settings {
            let who = self.servos.name(id);
            let answered = match self.port.ping(id) {
                Ok(p) if p.data.model == number => Ok(()),
                Ok(p) => Err(format!(
                    "{who} answers as model {}, but the profile names a {name} (model {number}): fit the right servo or correct the profile",
                    p.data.model
                )),
                Err(e) => Err(format!(
                    "{who} does not answer a ping ({e:?}): check its power, its cable, its id and the baud rate"
                )),
            };
            if let Err(why) = answered {
                if let Some(i) = index {
                    self.unchecked[i] = true;
                }
                problems.push(why);
                continue;
            }
            items.push((RETURN_DELAY_TIME, delay));
            let set = self.set(id, &items).and_then(|()| {
                // Velocity-based profile (drive mode bit 2 clear); the
                // watchdog last, torque being off, after clearing a fired one.
                let mode = self.read_item(id, DRIVE_MODE)?;
                if mode & 0b100 != 0 {
                    self.write_item(id, DRIVE_MODE, mode & !0b100)?;
                }
                self.write_item(id, BUS_WATCHDOG, 0)?;
                self.write_item(id, BUS_WATCHDOG, watchdog)?;
                items.push((BUS_WATCHDOG, watchdog));
                for &(item, value) in &items {
                    let read = self.read_item(id, item)?;
                    if read != value {
                        return Err(format!("{} reads back {read}, not {value}", item.name));
                    }
                }
                Ok(())
            });
            if let Err(why) = set {
                if let Some(i) = index {
                    self.unchecked[i] = true;
                }
                problems.push(format!("{who}: {why}: check the servo with DYNAMIXEL Wizard"));
            }
        }
        if problems.is_empty() {
            Ok(())
        } else {
            let more = if problems.len() > 1 { format!(" (and {} more)", problems.len() - 1) } else { String::new() };
            Err(format!("{}{more}", problems[0]))
        }
    }

    /// Torque off, then write each item that differs (an EEPROM item is
    /// written only if it must be: its writes wear it).
    fn set(&mut self, id: u8, items: &[(Item, u32)]) -> Result<(), String> {
        self.write_item(id, TORQUE_ENABLE, 0)?;
        for &(item, value) in items {
            if self.read_item(id, item)? != value {
                self.write_item(id, item, value)?;
            }
        }
        Ok(())
    }

    fn read_item(&mut self, id: u8, item: Item) -> Result<u32, String> {
        let data = self.port.read(id, item.address, item.size).map_err(|e| format!("reading {}: {e:?}", item.name))?;
        Ok(data.data.iter().rev().fold(0u32, |v, &b| (v << 8) | u32::from(b)))
    }

    fn write_item(&mut self, id: u8, item: Item, value: u32) -> Result<(), String> {
        let bytes = value.to_le_bytes();
        self.port
            .write(id, item.address, &bytes[..usize::from(item.size)])
            .map(|_| ())
            .map_err(|e| format!("writing {}: {e:?}", item.name))
    }

    /// One sync read of every servo's block; a servo that does not answer, or
    /// answers corrupt, shows `BUS` at once, and one with its alert bit set
    /// is asked which hardware error.
    fn read(&mut self) {
        let ids = self.servos.ids();
        let answers = self.sync_read(&ids);
        let mut present = [0u16; MOTORS];
        let mut readings = [None; MOTORS];
        let mut spindle = None;
        let mut alerted = Vec::new();
        for &id in &ids {
            let index = self.servos.winches.iter().find(|w| w.id == id).map(|w| w.index);
            let got = answers.iter().find(|(from, _)| *from == id).map(|(_, r)| r.clone());
            match got {
                Some(Ok((alert, mut reading))) => {
                    if let Some(i) = index {
                        // The turns a reboot took away, given back.
                        reading.position = reading.position.wrapping_add(self.seen.recovered[i]);
                    }
                    if alert {
                        alerted.push((id, index));
                    }
                    match index {
                        Some(i) => readings[i] = Some(reading),
                        None => spindle = Some(reading),
                    }
                }
                _ => {
                    if let Some(i) = index {
                        present[i] |= errors::BUS;
                    }
                }
            }
        }
        for (id, index) in alerted {
            let hardware = self.read_item(id, HARDWARE_ERROR_STATUS).unwrap_or(0) as u8;
            if let Some(i) = index {
                present[i] |= motor_errors(hardware);
            }
            tracing::warn!("dynamixel: {}: hardware error: {}", self.servos.name(id), hardware_names(hardware));
        }
        // Following error, against the goal the servo was last sent.
        if self.torque {
            for w in &self.servos.winches {
                if let (Some(limit), Some(r)) = (w.following_limit, readings[w.index])
                    && (self.seen.goals[w.index] - f64::from(r.position)).abs() > limit
                {
                    present[w.index] |= errors::FOLLOWING;
                }
            }
        }
        // A servo the check refused is a fault, but not one whose cause the
        // next read can see: a clear fault checks again.
        for (p, &u) in present.iter_mut().zip(&self.unchecked) {
            if u && !self.checked {
                *p |= errors::BUS;
            }
        }
        self.seen.present = present;
        self.seen.readings = readings;
        self.seen.spindle = spindle;
    }

    /// A sync read of every servo's block, each status taken by the id it
    /// carries: a servo that does not answer, or whose status fails its CRC,
    /// is missing from the answers, and only it. (`dynamixel2`'s own sync
    /// read takes the statuses in the list's order, so one silent servo
    /// would make every servo after it look wrong.) A refused or short
    /// block is an answer that says why.
    fn sync_read(&mut self, ids: &[u8]) -> Vec<Answer> {
        use dynamixel2::instructions::{instruction_id, packet_id};
        let mut answers: Vec<Answer> = Vec::with_capacity(ids.len());
        let sent = self.port.write_instruction(packet_id::BROADCAST, instruction_id::SYNC_READ, 4 + ids.len(), |b| {
            b[0..2].copy_from_slice(&READ_FROM.to_le_bytes());
            b[2..4].copy_from_slice(&READ_LENGTH.to_le_bytes());
            b[4..].copy_from_slice(ids);
        });
        if let Err(e) = sent {
            tracing::warn!("dynamixel: the sync read could not be sent: {e:?}");
            return answers;
        }
        // Every status's wire time (11 bytes and the block at 10 bits a byte)
        // and return delay, and room for a loaded machine.
        let each = f64::from(11 + READ_LENGTH) * 10.0 / f64::from(self.port.baud_rate().max(1))
            + f64::from(self.servos.return_delay) * 2e-6;
        let deadline = Instant::now() + Duration::from_secs_f64(each * ids.len() as f64) + READ_SLACK;
        // The statuses are decoded here, not by the crate: dynamixel2 0.9.1
        // does not unstuff FF FF FF FD FD (a velocity of -1 before a position
        // whose low byte is FD), which would shift the block.
        let port = &mut self.reader;
        let mut decoder = crate::dynamixel::packet::Decoder::default();
        let mut bytes = [0u8; 1024];
        let mut last = false;
        while answers.len() < ids.len() && !last {
            // Past the deadline, one last look at what has already come: a
            // pack the machine held up must not fault servos that answered.
            let left = deadline.saturating_duration_since(Instant::now());
            last = left.is_zero();
            if port.set_read_timeout(left.max(Duration::from_micros(1))).is_err() {
                break;
            }
            let n = match port.read(&mut bytes) {
                Ok(n) => n,
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => break,
                Err(e) => {
                    tracing::warn!("dynamixel: reading the bus: {e}");
                    break;
                }
            };
            for packet in decoder.push(&bytes[..n]) {
                // A corrupt status: its servo stays missing; read on.
                let Ok(p) = packet else { continue };
                let Some((&error, block)) = p.params.split_first() else { continue };
                if p.instruction != crate::dynamixel::packet::instruction::STATUS
                    || !ids.contains(&p.id)
                    || answers.iter().any(|(from, _)| *from == p.id)
                {
                    continue;
                }
                // An error number (not the alert bit) refuses the read.
                let reading = if error & 0x7F != 0 {
                    Err(format!("the servo refused the read (error {error:#04x})"))
                } else {
                    Reading::decode(block)
                        .filter(|_| block.len() == usize::from(READ_LENGTH))
                        .map(|r| (error & 0x80 != 0, r))
                        .ok_or_else(|| format!("a block of {} bytes", block.len()))
                };
                answers.push((p.id, reading));
            }
        }
        answers
    }

    /// Torque on or off. Arming starts the goals where the servos are, so
    /// arming moves nothing; torque goes on only once they are written.
    fn torque_to(&mut self, on: bool, arming: bool) {
        if on && (!self.torque || arming) {
            // Every winch's goal must be where it is: one that missed this
            // cycle's read waits for the next (its bus fault, if it lasts,
            // stops the arming).
            if self.servos.winches.iter().any(|w| self.seen.readings[w.index].is_none()) {
                return;
            }
            let at: [f64; MOTORS] =
                std::array::from_fn(|i| self.seen.readings[i].map_or(0.0, |r| f64::from(r.position)));
            self.interpolator = Interpolator::at(at);
            self.seen.goals = at;
            self.write_goals(self.now());
            self.spindle_goal = None;
            self.write_torque(1);
            self.torque = true;
        } else if !on && self.torque {
            self.write_torque(0);
            self.torque = false;
        }
    }

    fn write_torque(&mut self, value: u8) {
        let writes: Vec<SyncWriteData<[u8; 1]>> =
            self.servos.ids().into_iter().map(|id| SyncWriteData { motor_id: id, data: [value] }).collect();
        if let Err(e) = self.port.sync_write(TORQUE_ENABLE.address, 1, &writes) {
            tracing::error!("dynamixel: torque {value} could not be written: {e:?}");
        }
    }

    /// Brake from where each winch is and how fast it turns, at its profile
    /// acceleration: the goal becomes where it comes to rest.
    fn brake(&mut self) {
        let at: [f64; MOTORS] = std::array::from_fn(|i| {
            let Some(w) = self.servos.winches.iter().find(|w| w.index == i) else { return 0.0 };
            let Some(r) = self.seen.readings[i] else { return self.seen.goals[i] };
            let v = w.model.counts_per_s(f64::from(r.velocity));
            f64::from(r.position) + v * v.abs() / (2.0 * w.accel.max(f64::MIN_POSITIVE))
        });
        self.interpolator.hold(at);
        self.orders.spindle_rpm = 0.0;
    }

    fn write_goals(&mut self, now: f64) {
        let goals = self.interpolator.goal(now);
        let writes: Vec<SyncWriteData<[u8; 4]>> = self
            .servos
            .winches
            .iter()
            .map(|w| SyncWriteData {
                motor_id: w.id,
                data: counts(goals[w.index] - f64::from(self.seen.recovered[w.index])).to_le_bytes(),
            })
            .collect();
        if let Err(e) = self.port.sync_write(GOAL_POSITION.address, 4, &writes) {
            tracing::warn!("dynamixel: the goals could not be written: {e:?}");
        }
        self.seen.goals = goals;
        if let Some(s) = self.servos.spindle.clone() {
            let rpm = self.orders.spindle_rpm.clamp(0.0, s.max_rpm) / s.gear_ratio;
            let units = (rpm / s.model.rpm_per_velocity_unit).round() as i32;
            if self.spindle_goal != Some(units) && self.write_item(s.id, GOAL_VELOCITY, units as u32).is_ok() {
                self.spindle_goal = Some(units);
            }
        }
    }

    /// Reboot every servo whose alert bit or answer says it has a hardware
    /// error, keep each winch's turns across it, and check them all again.
    fn clear(&mut self) {
        self.write_torque(0);
        self.torque = false;
        let mut rebooted = Vec::new();
        for w in self.servos.winches.clone() {
            let hardware = self.read_item(w.id, HARDWARE_ERROR_STATUS).unwrap_or(0);
            if hardware != 0 {
                let before = self.seen.readings[w.index].map(|r| r.position);
                if let Err(e) = self.port.reboot(w.id) {
                    tracing::warn!("dynamixel: {}: reboot: {e:?}", self.servos.name(w.id));
                }
                rebooted.push((w, before));
            }
        }
        if let Some(s) = self.servos.spindle.clone()
            && self.read_item(s.id, HARDWARE_ERROR_STATUS).unwrap_or(0) != 0
        {
            let _ = self.port.reboot(s.id);
        }
        if !rebooted.is_empty() {
            std::thread::sleep(REBOOT_WAIT);
        }
        for (w, before) in rebooted {
            let Some(before) = before else { continue };
            if let Ok(after) = self.read_item(w.id, crate::dynamixel::table::PRESENT_POSITION) {
                let after = after as i32;
                let kept = super::servos::recover_turns(before, after, w.model.counts_per_rev);
                // The pack's zero for this motor moves by what the reboot took away.
                self.seen.recovered[w.index] = self.seen.recovered[w.index].wrapping_add(kept.wrapping_sub(after));
            }
        }
        self.checked = false;
        self.last_check = None;
        self.seen.present = [0; MOTORS];
        self.seen.cleared = self.orders.clear;
    }

    fn torque_off(&mut self) {
        for _ in 0..3 {
            self.write_torque(0);
        }
        tracing::info!("dynamixel: torque off");
    }
}

/// A goal in whole counts, within i32.
fn counts(goal: f64) -> i32 {
    goal.round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
}
