//! DYNAMIXEL X-series servos on one Protocol 2.0 bus as the pack's motors,
//! through the `dynamixel2` crate: winches in extended position mode (4), the
//! spindle, if on the bus, in velocity mode (1).
//!
//! The bus thread (`cycle`) owns the port; this side keeps what the pack's
//! state machine asks of a `Bus`: each motor's state, its latched errors,
//! the zero, the travel check. Goals go out in servo counts: the wire's
//! counts plus the zero.

pub mod cycle;
pub mod servos;

use super::bus::Bus;
use crate::link::limits::Limits;
use crate::link::protocol::{MOTORS, MotorReport, MotorState, errors};
use crate::profile::Profile;
use cycle::{Cycle, Orders, Seen, Shared};
use servos::Servos;
use std::sync::{Arc, Mutex};

pub struct DynamixelBus {
    servos: Servos,
    shared: Arc<Mutex<Shared>>,
    thread: Option<std::thread::JoinHandle<()>>,
    /// The orders as last handed over, and the latest the bus saw.
    orders: Orders,
    seen: Seen,
    states: [MotorState; MOTORS],
    /// Latched error bits, until cleared.
    errors: [u16; MOTORS],
    /// Servo counts at the wire's zero.
    zero: [i32; MOTORS],
    /// Which motors the bus drives.
    driven: [bool; MOTORS],
    emergency: Option<EmergencyStop>,
    /// Holding (a setpoint without the motion bit): the rest point is latched.
    holding: bool,
    /// Set zero has been done since the pack started.
    zeroed: bool,
}

/// A second handle on the bus's port that writes one packet: a broadcast
/// sync write of Torque Enable 0 to every servo.
#[derive(Clone)]
pub struct EmergencyStop {
    port: Arc<Mutex<dynamixel2::serial2::SerialPort>>,
    ids: Vec<u8>,
}

impl EmergencyStop {
    pub fn torque_off(&self) {
        let bytes = torque_off_packet(&self.ids);
        // A poisoned lock still holds a usable port.
        let port = match self.port.lock() {
            Ok(p) => p,
            Err(poisoned) => poisoned.into_inner(),
        };
        let _ = port.write_all(&bytes);
        let _ = port.flush();
    }
}

/// Sync write of Torque Enable (address 64, 1 byte) = 0 to `ids`.
pub fn torque_off_packet(ids: &[u8]) -> Vec<u8> {
    use crate::dynamixel::packet::{BROADCAST, Packet, instruction};
    let address = crate::dynamixel::table::TORQUE_ENABLE.address.to_le_bytes();
    let mut params = vec![address[0], address[1], 1, 0];
    for &id in ids {
        params.extend_from_slice(&[id, 0]);
    }
    Packet::new(BROADCAST, instruction::SYNC_WRITE, params).encode()
}

impl DynamixelBus {
    /// Open `path` at `baud` and start the bus thread: it checks every servo
    /// the profile names before the pack may arm.
    pub fn open(profile: &Profile, limits: &Limits, path: &str, baud: u32) -> Result<Self, String> {
        let servos = Servos::from_profile(profile, limits)?;
        // A cycle must fit well inside the servos' own watchdog, or they stop
        // by themselves between two cycles.
        let budget = crate::dynamixel::budget::Bus { baud, return_delay_us: f64::from(servos.return_delay) * 2.0 };
        let cycle = budget.cycle(servos.ids().len(), 4, usize::from(servos::READ_LENGTH));
        let watchdog = f64::from(servos.bus_watchdog) * 0.020;
        if cycle > watchdog / 2.0 {
            return Err(format!(
                "at {baud} baud one bus cycle of {} servos takes {:.1} ms, more than half their bus watchdog of {:.0} ms: \
                 set every servo to a faster baud rate (1000000 or more) with DYNAMIXEL Wizard, or raise bus_watchdog_ms",
                servos.ids().len(),
                cycle * 1e3,
                watchdog * 1e3
            ));
        }
        let port = dynamixel2::serial2::SerialPort::open(path, baud).map_err(|e| {
            format!(
                "cannot open the DYNAMIXEL bus {path} at {baud} baud: {e}; check the adapter is plugged in and the path"
            )
        })?;
        let emergency = port.try_clone().map_err(|e| format!("cannot use the DYNAMIXEL bus {path}: {e}"))?;
        let emergency = EmergencyStop { port: Arc::new(Mutex::new(emergency)), ids: servos.ids() };
        let reader = port.try_clone().map_err(|e| format!("cannot use the DYNAMIXEL bus {path}: {e}"))?;
        // Room for a sync read's statuses, and a fast sync read's one status.
        let port = dynamixel2::Bus::with_buffers(port, vec![0; 4096], vec![0; 1024])
            .map_err(|e| format!("cannot use the DYNAMIXEL bus {path}: {e:?}"))?;
        let mut bus = Self::start(port, reader, servos);
        bus.emergency = Some(emergency);
        Ok(bus)
    }

    /// What turns every servo's torque off from anywhere, a panic hook
    /// included, whatever the bus thread is doing.
    pub fn emergency_stop(&self) -> Option<EmergencyStop> {
        self.emergency.clone()
    }

    fn start(port: cycle::Port, reader: dynamixel2::serial2::SerialPort, servos: Servos) -> Self {
        // Not ready until the bus thread has checked every servo.
        let unchecked = Seen { not_ready: Some("the servos have not been checked yet".into()), ..Seen::default() };
        let shared = Arc::new(Mutex::new(Shared { orders: Orders::default(), seen: unchecked }));
        let cycle = Cycle::new(port, reader, servos.clone(), shared.clone());
        let thread = std::thread::Builder::new().name("dynamixel bus".into()).spawn(move || cycle.run()).ok();
        let mut driven = [false; MOTORS];
        for w in &servos.winches {
            driven[w.index] = true;
        }
        DynamixelBus {
            servos,
            shared,
            thread,
            orders: Orders::default(),
            seen: Seen { not_ready: Some("the servos have not been checked yet".into()), ..Seen::default() },
            states: [MotorState::Disabled; MOTORS],
            errors: [0; MOTORS],
            zero: [0; MOTORS],
            driven,
            emergency: None,
            holding: false,
            zeroed: false,
        }
    }

    pub fn servos(&self) -> &Servos {
        &self.servos
    }

    fn hand_over(&mut self) {
        if let Ok(mut s) = self.shared.lock() {
            s.orders = self.orders.clone();
        }
    }

    fn position(&self, i: usize) -> Option<i32> {
        self.seen.readings[i].map(|r| r.position.wrapping_sub(self.zero[i]))
    }
}

impl Bus for DynamixelBus {
    fn step(&mut self, now: f64) {
        // The bus thread stops the servos if these stamps stop coming.
        self.orders.stepped = now;
        if let Ok(mut s) = self.shared.lock() {
            self.seen = s.seen.clone();
            s.orders.stepped = now;
        }
        // Until the bus has carried out a clear, what it saw is from before it.
        let current = self.seen.cleared == self.orders.clear;
        for i in 0..MOTORS {
            if current {
                self.errors[i] |= self.seen.present[i];
            }
            if self.errors[i] & errors::FAULTS != 0 {
                self.states[i] = match self.states[i] {
                    MotorState::Enabled => MotorState::QuickStop,
                    MotorState::QuickStop | MotorState::Fault => self.states[i],
                    MotorState::Disabled | MotorState::Ready => MotorState::Fault,
                };
            }
        }
    }

    fn not_ready(&self) -> Option<String> {
        if self.seen.cleared != self.orders.clear {
            return Some("the servos are still being rebooted and checked after clear fault".into());
        }
        self.seen.not_ready.clone()
    }

    fn enable(&mut self) {
        for (i, s) in self.states.iter_mut().enumerate() {
            if self.driven[i] {
                *s = MotorState::Enabled;
            }
        }
        self.orders.torque = true;
        self.orders.arming += 1;
        self.holding = false;
        self.hand_over();
    }

    fn set_targets(&mut self, targets: &[i32; MOTORS]) {
        for (i, &t) in targets.iter().enumerate() {
            let Some(w) = self.servos.winches.iter().find(|w| w.index == i) else { continue };
            if (w.travel[0]..=w.travel[1]).contains(&t) {
                self.orders.targets[i] = f64::from(t) + f64::from(self.zero[i]);
                self.errors[i] &= !errors::SETPOINT_OUT_OF_RANGE;
            } else {
                self.errors[i] |= errors::SETPOINT_OUT_OF_RANGE;
            }
        }
        self.holding = false;
        self.orders.target_count += 1;
        self.hand_over();
    }

    /// Latched: a hold on every setpoint would set the goal to where the
    /// servo is each cycle, and a loaded winch would creep.
    fn hold(&mut self) {
        if !self.holding {
            self.holding = true;
            self.orders.brake += 1;
            self.hand_over();
        }
    }

    fn quick_stop(&mut self) {
        for s in &mut self.states {
            if *s == MotorState::Enabled {
                *s = MotorState::QuickStop;
            }
        }
        self.orders.brake += 1;
        self.orders.spindle_rpm = 0.0;
        self.hand_over();
    }

    fn release(&mut self) {
        for (s, e) in self.states.iter_mut().zip(&self.errors) {
            *s = if e & errors::FAULTS != 0 { MotorState::Fault } else { MotorState::Disabled };
        }
        self.orders.torque = false;
        self.orders.spindle_rpm = 0.0;
        self.hand_over();
    }

    fn flag(&mut self, bits: u16) {
        for (e, &d) in self.errors.iter_mut().zip(&self.driven) {
            if d {
                *e |= bits;
            }
        }
    }

    fn faulted(&self) -> bool {
        self.errors.iter().any(|e| e & errors::FAULTS != 0)
    }

    /// A servo that did not answer the last read. (A hardware error is
    /// cleared by the reboot a clear makes; if its cause remains, the servo
    /// latches it again and the pack faults again.)
    fn cause_present(&self) -> bool {
        self.seen.readings.iter().zip(&self.driven).any(|(r, &d)| d && r.is_none())
    }

    fn clear(&mut self) -> bool {
        self.errors = [0; MOTORS];
        for s in &mut self.states {
            *s = MotorState::Disabled;
        }
        self.orders.clear += 1;
        self.hand_over();
        true
    }

    /// Only with every winch answering: a zero some motors missed is no zero.
    fn set_zero(&mut self) -> bool {
        if self.servos.winches.iter().any(|w| self.seen.readings[w.index].is_none()) {
            return false;
        }
        for i in 0..MOTORS {
            if let Some(r) = self.seen.readings[i] {
                self.zero[i] = r.position;
            }
        }
        self.zeroed = true;
        true
    }

    fn needs_zero(&self) -> bool {
        !self.zeroed
    }

    fn at_rest(&self) -> bool {
        self.servos.winches.iter().all(|w| self.seen.readings[w.index].is_none_or(|r| r.velocity == 0 && !r.moving))
    }

    fn set_spindle(&mut self, rpm: f64) {
        if self.orders.spindle_rpm != rpm {
            self.orders.spindle_rpm = rpm;
            self.hand_over();
        }
    }

    fn spindle_rpm(&self) -> f64 {
        match (&self.servos.spindle, self.seen.spindle) {
            (Some(s), Some(r)) => {
                (s.model.counts_per_s(f64::from(r.velocity)) / f64::from(s.model.counts_per_rev) * 60.0 * s.gear_ratio)
                    .abs()
            }
            _ => 0.0,
        }
    }

    fn reports(&mut self) -> [MotorReport; MOTORS] {
        std::array::from_fn(|i| {
            let w = self.servos.winches.iter().find(|w| w.index == i);
            let (Some(w), Some(r)) = (w, self.seen.readings[i]) else {
                return MotorReport { state: self.states[i], errors: self.errors[i], ..MotorReport::default() };
            };
            let torque = matches!(self.states[i], MotorState::Enabled | MotorState::QuickStop);
            let current = w.model.ma_per_current_unit.map_or(0.0, |ma| f64::from(r.current) * ma);
            MotorReport {
                position: self.position(i).unwrap_or(0),
                velocity: w.model.counts_per_s(f64::from(r.velocity)).round() as i32,
                current_ma: if torque {
                    current.round().clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16
                } else {
                    0
                },
                temperature_decidegrees: i16::from(r.temperature) * 10,
                state: self.states[i],
                errors: self.errors[i],
            }
        })
    }

    fn shut_down(&mut self) {
        self.orders.torque = false;
        self.orders.quit = true;
        self.hand_over();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for DynamixelBus {
    /// The bus thread turns the torque off on its way out.
    fn drop(&mut self) {
        self.shut_down();
    }
}

impl std::fmt::Debug for DynamixelBus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DynamixelBus")
            .field("servos", &self.servos)
            .field("states", &self.states)
            .field("errors", &self.errors)
            .finish_non_exhaustive()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamixel::packet::Decoder;

    /// The manual's sync write example has this layout: address, length, then
    /// id and data for each servo.
    #[test]
    fn the_torque_off_packet_is_a_sync_write_of_address_64() {
        let bytes = torque_off_packet(&[1, 2]);
        let mut decoded = Decoder::default().push(&bytes);
        assert_eq!(decoded.len(), 1, "one packet");
        let packet = decoded.remove(0).expect("a whole packet");
        assert_eq!(packet.id, 0xFE);
        assert_eq!(packet.instruction, 0x83);
        assert_eq!(packet.params, vec![64, 0, 1, 0, 1, 0, 2, 0]);
    }
}
