//! One simulated X-series servo: its control table (table.rs), how it
//! answers the bus (servo.rs), and a physical model in explicit time
//! (`step`): the profile generator, the motor following it, its current,
//! winding temperature, hardware errors and the bus watchdog, as the
//! XM430-W350 e-manual (ROBOTIS-GIT/emanual docs/en/dxl/x/xm430-w350.md and
//! the `_includes/en/dxl/control_table_*.md` it includes) describes them.
//!
//! Modelled: operating modes 1 (velocity), 3 (position), 4 (extended
//! position; 5, current-based position, moves as 4); the velocity-based
//! profile (drive mode bit 2, the time-based profile, is left out, and so is
//! drive mode bit 0, reverse direction, and the homing offset). Not modelled:
//! PWM and current control (modes 16 and 0 hold still), the PID gains (the
//! motor follows its profile exactly unless it saturates), the no-load speed
//! limit, back-driving with torque off, reg write/action, bulk reads.
//!
//! The load model's constants are this simulation's, not the manual's: they
//! give an XM430-W350 at 12 V its stall current (2.3 A, the spec table) and a
//! plausible current for moving and accelerating.

use std::time::Instant;

use super::packet::Packet;
use super::servo::{self, Answer, WATCHDOG_ERROR};
use super::table::{
    BUS_WATCHDOG, CURRENT_LIMIT, EXTENDED_POSITION, FIRMWARE_VERSION, GOAL_POSITION, GOAL_VELOCITY,
    HARDWARE_ERROR_STATUS, MAX_VOLTAGE_LIMIT, MIN_VOLTAGE_LIMIT, MOVING, MOVING_STATUS, MOVING_THRESHOLD,
    OPERATING_MODE, POSITION, POSITION_TRAJECTORY, PRESENT_CURRENT, PRESENT_INPUT_VOLTAGE, PRESENT_POSITION,
    PRESENT_PWM, PRESENT_TEMPERATURE, PRESENT_VELOCITY, PROFILE_ACCELERATION, PROFILE_VELOCITY, PWM_LIMIT,
    REALTIME_TICK, SHUTDOWN, TEMPERATURE_LIMIT, TORQUE_ENABLE, Table, VELOCITY, VELOCITY_LIMIT, VELOCITY_TRAJECTORY,
    hardware_error,
};

/// Encoder counts per output revolution (0.088 deg a count), the velocity
/// unit (rpm) and the acceleration unit (rev/min^2): the X-series' (`models`).
pub const COUNTS_PER_REV: f64 = super::models::X_SERIES_COUNTS_PER_REV as f64;
pub const RPM_PER_UNIT: f64 = super::models::X_SERIES_VELOCITY;
pub const REV_PER_MIN2_PER_UNIT: f64 = super::models::X_SERIES_ACCEL;
/// Current unit (Present Current, Current Limit) of the XM430, mA.
pub const MA_PER_UNIT: f64 = 2.69;
/// The firmware the simulated servos report: fast sync read needs v45 or
/// above on the X430/540 (Protocol 2.0, Fast Sync Read), bus watchdog v38.
pub const FIRMWARE: u8 = 48;
/// How long the current may stay at the motor's maximum output before the
/// overload error: the manual says only "persistent load"; this is the sim's.
pub const OVERLOAD_AFTER_S: f64 = 1.0;

/// Stall current at 12.0 V (XM430-W350 spec: 4.1 N.m, 2.3 A): the winding
/// resistance is 12.0 / 2.3 ohm.
const STALL_MA_AT_12V: f64 = 2300.0;
/// Current per rpm of speed (friction) and per rpm/s of acceleration
/// (inertia), mA: the sim's.
const MA_PER_RPM: f64 = 2.0;
const MA_PER_RPM_PER_S: f64 = 0.5;
/// Winding to ambient: thermal resistance, K/W, and time constant, s (the
/// sim's: a stall for minutes overheats it, as the manual warns).
const THERMAL_RESISTANCE: f64 = 3.6;
const THERMAL_TAU_S: f64 = 60.0;
/// The longest physics step; `step` cuts longer ones.
const SUBSTEP_S: f64 = 1e-3;

/// Counts/s of a velocity in 0.229 rpm units.
pub fn counts_per_s(units: f64) -> f64 {
    units * RPM_PER_UNIT / 60.0 * COUNTS_PER_REV
}

/// Counts/s^2 of an acceleration in 214.577 rev/min^2 units.
pub fn counts_per_s2(units: f64) -> f64 {
    units * REV_PER_MIN2_PER_UNIT / 3600.0 * COUNTS_PER_REV
}

/// Moving Status (123) bits.
pub mod moving_status {
    pub const IN_POSITION: u8 = 0x01;
    pub const PROFILE_ONGOING: u8 = 0x02;
    pub const FOLLOWING_ERROR: u8 = 0x08;
    pub const RECTANGULAR: u8 = 0x10;
    pub const TRIANGULAR: u8 = 0x20;
    pub const TRAPEZOIDAL: u8 = 0x30;
}

/// Faults a test injects; `restore` takes them all away.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Faults {
    /// Off the bus: it neither takes instructions nor answers.
    silent: bool,
    /// A jammed drum: the motor needs more than it can give whenever torque is on.
    jammed: bool,
    /// Heat put into the winding besides its own I^2 R, W.
    heat_w: f64,
    /// Status packets still to be corrupted.
    corrupt: u32,
}

/// One simulated servo.
#[derive(Debug, Clone)]
pub struct SimServo {
    table: Table,
    /// The output shaft, counts, multi-turn, and its speed, counts/s.
    position: f64,
    velocity: f64,
    acceleration: f64,
    /// The profile generator's state: it drives `position` unless the motor saturates.
    trajectory: f64,
    trajectory_velocity: f64,
    /// A Goal Position(116) profile under way (Moving Status bit 1).
    profile_ongoing: bool,
    profile_type: u8,
    following_error: bool,
    current_ma: f64,
    temperature: f64,
    ambient: f64,
    voltage: f64,
    load_ma: f64,
    saturated_s: f64,
    since_instruction_s: f64,
    tick_ms: f64,
    faults: Faults,
    /// When an instruction first changed Goal Position(116) since the last
    /// `take_goal_changed`: for benches timing a goal's arrival.
    goal_changed: Option<Instant>,
}

impl SimServo {
    /// A servo as it leaves the factory (the manual's initial values), at
    /// rest at position 0, 25 C, on 12.0 V.
    pub fn new(model: u16, id: u8) -> SimServo {
        let mut table = Table::new(model, id);
        table.set(FIRMWARE_VERSION, u32::from(FIRMWARE));
        let mut servo = SimServo {
            table,
            position: 0.0,
            velocity: 0.0,
            acceleration: 0.0,
            trajectory: 0.0,
            trajectory_velocity: 0.0,
            profile_ongoing: false,
            profile_type: 0,
            following_error: false,
            current_ma: 0.0,
            temperature: 25.0,
            ambient: 25.0,
            voltage: 12.0,
            load_ma: 0.0,
            saturated_s: 0.0,
            since_instruction_s: 0.0,
            tick_ms: 0.0,
            faults: Faults::default(),
            goal_changed: None,
        };
        servo.publish();
        servo.table.set(GOAL_POSITION, servo.present_position() as u32);
        servo
    }

    /// The control table, as the bus would read it.
    pub fn table(&self) -> &Table {
        &self.table
    }

    /// The control table to change directly (a test setting up a servo as
    /// if configured beforehand); no bus rule applies.
    pub fn table_mut(&mut self) -> &mut Table {
        &mut self.table
    }

    pub fn id(&self) -> u8 {
        self.table.get(super::table::ID) as u8
    }

    /// The shaft, counts (multi-turn).
    pub fn position(&self) -> f64 {
        self.position
    }

    /// Put the shaft somewhere (turned by hand, torque off).
    pub fn set_position(&mut self, counts: f64) {
        self.position = counts;
        self.trajectory = counts;
        self.publish();
    }

    /// Shaft speed, rpm.
    pub fn velocity_rpm(&self) -> f64 {
        self.velocity / COUNTS_PER_REV * 60.0
    }

    pub fn current_ma(&self) -> f64 {
        self.current_ma
    }

    /// Winding temperature, C.
    pub fn temperature(&self) -> f64 {
        self.temperature
    }

    /// The current the motor needs to hold its load at rest, mA (the cable's
    /// tension on the drum); signed as Present Current.
    pub fn set_load_ma(&mut self, ma: f64) {
        self.load_ma = ma;
    }

    pub fn set_ambient(&mut self, celsius: f64) {
        self.ambient = celsius;
    }

    pub fn set_input_voltage(&mut self, volts: f64) {
        self.voltage = volts;
    }

    /// Fault: off the bus (cable cut, power lost to it): no instruction
    /// reaches it and it answers none.
    pub fn set_silent(&mut self, silent: bool) {
        self.faults.silent = silent;
    }

    pub fn is_silent(&self) -> bool {
        self.faults.silent
    }

    /// Fault: the drum jams; with torque on the current sits at the maximum
    /// output, and after `OVERLOAD_AFTER_S` the overload error follows.
    pub fn inject_overload(&mut self) {
        self.faults.jammed = true;
    }

    /// Fault: `watts` of heat into the winding besides its own I^2 R.
    pub fn inject_overheating(&mut self, watts: f64) {
        self.faults.heat_w = watts;
    }

    /// Fault: the next `n` status packets go out with a byte flipped after
    /// their CRC was computed.
    pub fn corrupt_next(&mut self, n: u32) {
        self.faults.corrupt = n;
    }

    /// Take every injected fault away (a latched hardware error stays, as on
    /// a real servo, until a reboot).
    pub fn restore(&mut self) {
        self.faults = Faults::default();
    }

    /// When an instruction first changed Goal Position since the last call;
    /// the next change after this call is stamped anew.
    pub fn take_goal_changed(&mut self) -> Option<Instant> {
        self.goal_changed.take()
    }

    /// Whether the status packet about to go out is to be corrupted (and one
    /// fewer to come).
    pub fn take_corruption(&mut self) -> bool {
        let corrupt = self.faults.corrupt > 0;
        self.faults.corrupt = self.faults.corrupt.saturating_sub(1);
        corrupt
    }

    /// Seconds each status waits before it goes out: Return Delay Time(9), 2 us units.
    pub fn return_delay_s(&self) -> f64 {
        f64::from(self.table.get(super::table::RETURN_DELAY_TIME)) * 2e-6
    }

    /// An instruction packet on the bus: what the servo answers, and what
    /// the instruction does to it.
    pub fn handle(&mut self, packet: &Packet) -> Answer {
        if self.faults.silent {
            return Answer::Silent;
        }
        // Bus Watchdog(98): "The communication is defined as all the
        // Instruction Packet in the DYNAMIXEL Protocol": any one restarts it.
        self.since_instruction_s = 0.0;
        let torque = self.torque();
        let mode = self.table.get(OPERATING_MODE);
        let goal = self.table.get(GOAL_POSITION);
        let answer = servo::answer(&mut self.table, packet);
        if let Answer::Reboot(status) = answer {
            self.reboot();
            return status.map_or(Answer::Silent, Answer::Status);
        }
        if self.table.get(OPERATING_MODE) != mode {
            self.mode_changed();
        }
        if !torque && self.torque() {
            self.torque_on();
        } else if goal != self.table.get(GOAL_POSITION) {
            self.new_goal();
        }
        if goal != self.table.get(GOAL_POSITION) && self.goal_changed.is_none() {
            self.goal_changed = Some(Instant::now());
        }
        self.publish();
        answer
    }

    /// Advance `dt` seconds.
    pub fn step(&mut self, dt: f64) {
        let mut left = dt.max(0.0);
        while left > 0.0 {
            let h = left.min(SUBSTEP_S);
            self.substep(h);
            left -= h;
        }
        self.publish();
    }

    fn torque(&self) -> bool {
        self.table.get(TORQUE_ENABLE) != 0
    }

    fn mode(&self) -> u8 {
        self.table.get(OPERATING_MODE) as u8
    }

    fn present_position(&self) -> i32 {
        self.position.round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
    }

    /// Present Position reset to within one turn: on a switch to position
    /// mode, torque on in position mode, power on and reboot (the manual's
    /// note on Present Position(132)).
    fn within_one_turn(&mut self) {
        self.position = self.position.round().rem_euclid(COUNTS_PER_REV);
        self.trajectory = self.position;
    }

    /// "Switching Operating Mode will reset ... Profile Velocity(112),
    /// Profile Acceleration(108): Reset to '0'; Goal PWM(100), Goal
    /// Current(102): Reset to PWM Limit(36), Current Limit(38)."
    fn mode_changed(&mut self) {
        self.table.set(PROFILE_VELOCITY, 0);
        self.table.set(PROFILE_ACCELERATION, 0);
        self.table.set(super::table::GOAL_PWM, self.table.get(PWM_LIMIT));
        self.table.set(super::table::GOAL_CURRENT, self.table.get(CURRENT_LIMIT));
        if self.mode() == POSITION {
            self.within_one_turn();
        }
        self.publish();
    }

    fn torque_on(&mut self) {
        if self.table.get(HARDWARE_ERROR_STATUS) & self.table.get(SHUTDOWN) != 0 {
            // "REBOOT is the only method to reset Torque Enable(64) to '1'
            // after the shutdown."
            self.table.set(TORQUE_ENABLE, 0);
            return;
        }
        if self.mode() == POSITION {
            self.within_one_turn();
        }
        // The goal starts where the shaft is, so that torque on moves nothing.
        self.trajectory = self.position;
        self.trajectory_velocity = 0.0;
        self.profile_ongoing = false;
        self.since_instruction_s = 0.0;
        self.publish();
        self.table.set(GOAL_POSITION, self.present_position() as u32);
    }

    /// A new Goal Position(116): a new profile from the present state
    /// (velocity override), its type for Moving Status(123) by the manual's
    /// table of conditions.
    fn new_goal(&mut self) {
        if !self.torque() {
            return;
        }
        let v = f64::from(self.table.get(PROFILE_VELOCITY));
        let a = f64::from(self.table.get(PROFILE_ACCELERATION));
        let distance = (f64::from(self.table.signed(GOAL_POSITION)) - self.trajectory).abs();
        self.profile_type = if v == 0.0 {
            0
        } else if a == 0.0 {
            moving_status::RECTANGULAR
        } else if distance >= counts_per_s(v).powi(2) / counts_per_s2(a) {
            moving_status::TRAPEZOIDAL
        } else {
            // "Triangular velocity profile is configured when Rectangular
            // velocity profile cannot reach to the Profile Velocity(112)."
            moving_status::TRIANGULAR
        };
        self.profile_ongoing = true;
    }

    /// Reboot: the table as the EEPROM keeps it with the RAM area's initial
    /// values (torque off, hardware error cleared), the shaft where it is,
    /// Present Position within one turn.
    fn reboot(&mut self) {
        self.table = self.table.rebooted();
        self.table.set(FIRMWARE_VERSION, u32::from(FIRMWARE));
        self.within_one_turn();
        self.velocity = 0.0;
        self.acceleration = 0.0;
        self.trajectory_velocity = 0.0;
        self.profile_ongoing = false;
        self.following_error = false;
        self.saturated_s = 0.0;
        self.since_instruction_s = 0.0;
        self.publish();
        self.table.set(GOAL_POSITION, self.present_position() as u32);
    }

    /// The most current the motor can give, mA: its stall current at the
    /// input voltage, or the Current Limit(38) if lower.
    fn max_output_ma(&self) -> f64 {
        let stall = STALL_MA_AT_12V * self.voltage / 12.0;
        stall.min(f64::from(self.table.get(CURRENT_LIMIT)) * MA_PER_UNIT)
    }

    fn substep(&mut self, h: f64) {
        self.tick_ms += h * 1e3;
        self.watchdog(h);
        let (position, velocity) = (self.position, self.velocity);
        if self.torque() {
            match self.mode() {
                VELOCITY => self.velocity_profile(h),
                POSITION | EXTENDED_POSITION | 5 => self.position_profile(h),
                _ => {}
            }
        } else {
            self.trajectory = self.position;
            self.trajectory_velocity = 0.0;
            self.profile_ongoing = false;
        }
        // The motor follows its trajectory if it has the current to.
        let acceleration = (self.trajectory_velocity - velocity) / h;
        let rpm = self.trajectory_velocity / COUNTS_PER_REV * 60.0;
        let rpm_per_s = acceleration / COUNTS_PER_REV * 60.0;
        // What it takes to hold and turn decides a stall; the inertial part
        // is what accelerating adds, up to what is left (a step or a
        // rectangular profile accelerates as hard as the motor can).
        let holding = self.load_ma + MA_PER_RPM * rpm;
        let max = self.max_output_ma();
        let demand = (holding + MA_PER_RPM_PER_S * rpm_per_s).clamp(-max, max);
        let saturated = self.torque() && (self.faults.jammed || holding.abs() >= max);
        if !self.torque() {
            self.current_ma = 0.0;
            self.velocity = 0.0;
            self.acceleration = 0.0;
            self.saturated_s = 0.0;
        } else if saturated {
            // Stalled: it holds where it is and the profile starts again from here.
            self.current_ma = if holding < 0.0 { -max } else { max };
            self.position = position;
            self.velocity = 0.0;
            self.acceleration = 0.0;
            self.trajectory = position;
            self.trajectory_velocity = 0.0;
            self.following_error = true;
            self.saturated_s += h;
        } else {
            self.current_ma = demand;
            self.position = self.trajectory;
            self.velocity = self.trajectory_velocity;
            self.acceleration = acceleration;
            self.following_error = false;
            self.saturated_s = 0.0;
        }
        // Winding temperature: dT/dt = (P R_th - (T - ambient)) / tau.
        let ohms = 12.0 / (STALL_MA_AT_12V * 1e-3);
        let watts = (self.current_ma * 1e-3).powi(2) * ohms + self.faults.heat_w;
        self.temperature += (watts * THERMAL_RESISTANCE - (self.temperature - self.ambient)) / THERMAL_TAU_S * h;
        self.hardware_errors();
    }

    /// Bus Watchdog(98): with torque on and 1 ~ 127 (20 ms units) set, no
    /// instruction packet for longer stops the servo ("the Profile
    /// Acceleration(108) and Profile Velocity(112) are applied as '0'": at
    /// once), and it becomes -1, the goals read-only until it is written 0.
    fn watchdog(&mut self, h: f64) {
        let limit = self.table.get(BUS_WATCHDOG);
        if !self.torque() || limit == 0 || limit == WATCHDOG_ERROR {
            self.since_instruction_s = 0.0;
            return;
        }
        self.since_instruction_s += h;
        if self.since_instruction_s > f64::from(limit) * 0.020 {
            self.table.set(BUS_WATCHDOG, WATCHDOG_ERROR);
            self.trajectory = self.position;
            self.trajectory_velocity = 0.0;
            self.profile_ongoing = false;
            self.table.set(GOAL_POSITION, self.present_position() as u32);
            self.table.set(GOAL_VELOCITY, 0);
        }
    }

    fn position_profile(&mut self, h: f64) {
        let goal = f64::from(self.table.signed(GOAL_POSITION));
        let limit = counts_per_s(f64::from(self.table.get(VELOCITY_LIMIT)));
        let profile = counts_per_s(f64::from(self.table.get(PROFILE_VELOCITY)));
        // Profile Velocity 0: "Profile not used"; the Velocity Limit bounds it.
        let vmax = if profile == 0.0 { limit } else { profile.min(limit) };
        let a = counts_per_s2(f64::from(self.table.get(PROFILE_ACCELERATION)));
        let (p, v) = (self.trajectory, self.trajectory_velocity);
        let e = goal - p;
        // The fastest speed at the end of this step from which it still stops
        // at the goal decelerating at `a`: w^2 = 2 a (|e| - (v + w) h / 2),
        // the distance this step covers taken off first.
        let stopping = if a > 0.0 {
            let ah = a * h;
            let disc = ah * ah - 4.0 * (ah * v * e.signum() - 2.0 * a * e.abs());
            (0.5 * (disc.max(0.0).sqrt() - ah)).max(0.0)
        } else {
            f64::INFINITY
        };
        let target = e.signum() * vmax.min(stopping);
        let next = if a > 0.0 { v + (target - v).clamp(-a * h, a * h) } else { target };
        let moved = 0.5 * (v + next) * h;
        if e == 0.0 && v == 0.0 {
            self.profile_ongoing = false;
        } else if (moved - e) * e.signum() >= 0.0 || (e.abs() < 0.5 && v.abs() <= a.max(1.0) * h) {
            // Arrived (or would pass it this step).
            self.trajectory = goal;
            self.trajectory_velocity = 0.0;
            self.profile_ongoing = false;
        } else {
            self.trajectory = p + moved;
            self.trajectory_velocity = next;
        }
    }

    /// Velocity mode: Goal Velocity(104) reached at Profile Acceleration(108).
    fn velocity_profile(&mut self, h: f64) {
        let goal = counts_per_s(f64::from(self.table.signed(GOAL_VELOCITY)));
        let a = counts_per_s2(f64::from(self.table.get(PROFILE_ACCELERATION)));
        let v = self.trajectory_velocity;
        let next = if a > 0.0 { v + (goal - v).clamp(-a * h, a * h) } else { goal };
        self.trajectory += 0.5 * (v + next) * h;
        self.trajectory_velocity = next;
        self.profile_ongoing = next != goal;
        self.profile_type = if a > 0.0 { moving_status::TRAPEZOIDAL } else { 0 };
    }

    /// Hardware Error Status(70): each error sets its bit (and stays until a
    /// reboot); one in Shutdown(63) turns torque off.
    fn hardware_errors(&mut self) {
        let mut found = 0;
        if self.temperature > f64::from(self.table.get(TEMPERATURE_LIMIT)) {
            found |= hardware_error::OVERHEATING;
        }
        if self.saturated_s >= OVERLOAD_AFTER_S {
            found |= hardware_error::OVERLOAD;
        }
        let decivolts = self.voltage * 10.0;
        if decivolts > f64::from(self.table.get(MAX_VOLTAGE_LIMIT)) + 0.5
            || decivolts < f64::from(self.table.get(MIN_VOLTAGE_LIMIT)) - 0.5
        {
            found |= hardware_error::INPUT_VOLTAGE;
        }
        let errors = self.table.get(HARDWARE_ERROR_STATUS) as u8 | found;
        self.table.set(HARDWARE_ERROR_STATUS, u32::from(errors));
        if errors & self.table.get(SHUTDOWN) as u8 != 0 && self.torque() {
            self.table.set(TORQUE_ENABLE, 0);
            self.current_ma = 0.0;
            self.velocity = 0.0;
            self.trajectory = self.position;
            self.trajectory_velocity = 0.0;
            self.profile_ongoing = false;
        }
    }

    /// The present values into the table.
    fn publish(&mut self) {
        let in_position = self.in_position();
        let max = self.max_output_ma().max(1.0);
        let t = &mut self.table;
        t.set(REALTIME_TICK, (self.tick_ms as u64 % 32768) as u32);
        t.set(PRESENT_POSITION, self.position.round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32 as u32);
        let units = |counts_per_s: f64| (counts_per_s / COUNTS_PER_REV * 60.0 / RPM_PER_UNIT).round() as i32 as u32;
        t.set(PRESENT_VELOCITY, units(self.velocity));
        t.set(VELOCITY_TRAJECTORY, units(self.trajectory_velocity));
        t.set(
            POSITION_TRAJECTORY,
            self.trajectory.round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32 as u32,
        );
        let current = (self.current_ma / MA_PER_UNIT).round().clamp(-32768.0, 32767.0) as i16;
        t.set(PRESENT_CURRENT, u32::from(current as u16));
        let pwm = (self.current_ma / max * f64::from(t.get(PWM_LIMIT))).round().clamp(-885.0, 885.0) as i16;
        t.set(PRESENT_PWM, u32::from(pwm as u16));
        t.set(PRESENT_TEMPERATURE, self.temperature.round().clamp(0.0, 255.0) as u32);
        t.set(PRESENT_INPUT_VOLTAGE, (self.voltage * 10.0).round().clamp(0.0, 65535.0) as u32);
        let velocity_units = (self.velocity / COUNTS_PER_REV * 60.0 / RPM_PER_UNIT).abs();
        let moving = self.profile_ongoing || velocity_units > f64::from(t.get(MOVING_THRESHOLD));
        t.set(MOVING, u32::from(moving));
        let mut status = self.profile_type;
        if self.profile_ongoing {
            status |= moving_status::PROFILE_ONGOING;
        } else if in_position {
            status |= moving_status::IN_POSITION;
        }
        if self.following_error {
            status |= moving_status::FOLLOWING_ERROR;
        }
        self.table.set(MOVING_STATUS, u32::from(status));
    }

    fn in_position(&self) -> bool {
        self.torque()
            && self.mode() != VELOCITY
            && (f64::from(self.table.signed(GOAL_POSITION)) - self.position).abs() < 1.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamixel::packet::{BROADCAST, instruction};
    use crate::dynamixel::servo::{ALERT, DATA_LIMIT_ERROR, DATA_RANGE_ERROR};

    fn write(servo: &mut SimServo, address: u16, data: &[u8]) -> Answer {
        let mut p = address.to_le_bytes().to_vec();
        p.extend_from_slice(data);
        let id = servo.id();
        servo.handle(&Packet::new(id, instruction::WRITE, p))
    }

    fn error_of(answer: &Answer) -> u8 {
        match answer {
            Answer::Status(s) => s.params[0],
            other => panic!("{other:?}"),
        }
    }

    /// A winch: extended position, the given profile, torque on.
    fn winch(velocity: u32, acceleration: u32) -> SimServo {
        let mut s = SimServo::new(1020, 1);
        write(&mut s, OPERATING_MODE.address, &[EXTENDED_POSITION]);
        write(&mut s, PROFILE_VELOCITY.address, &velocity.to_le_bytes());
        write(&mut s, PROFILE_ACCELERATION.address, &acceleration.to_le_bytes());
        write(&mut s, TORQUE_ENABLE.address, &[1]);
        s
    }

    #[test]
    fn factory_values_are_the_manuals() {
        let s = SimServo::new(1020, 7);
        let t = s.table();
        // XM430-W350 control table: initial values.
        assert_eq!(t.get(super::super::table::RETURN_DELAY_TIME), 250);
        assert_eq!(s.return_delay_s(), 500e-6);
        assert_eq!(t.get(OPERATING_MODE), 3);
        assert_eq!(t.get(super::super::table::STATUS_RETURN_LEVEL), 2);
        assert_eq!(t.get(MOVING_THRESHOLD), 10);
        assert_eq!((t.get(MAX_VOLTAGE_LIMIT), t.get(MIN_VOLTAGE_LIMIT), t.get(PWM_LIMIT)), (160, 95, 885));
        assert_eq!((t.get(TEMPERATURE_LIMIT), t.get(SHUTDOWN), t.get(VELOCITY_LIMIT)), (80, 52, 350));
        assert_eq!(t.get(PRESENT_INPUT_VOLTAGE), 120);
        assert_eq!(t.get(PRESENT_TEMPERATURE), 25);
        assert_eq!(t.get(TORQUE_ENABLE), 0);
    }

    #[test]
    fn the_first_goal_change_since_the_last_take_is_stamped() {
        let mut s = winch(100, 50);
        s.take_goal_changed();
        write(&mut s, GOAL_POSITION.address, &0i32.to_le_bytes());
        assert_eq!(s.take_goal_changed(), None, "the same goal is no change");
        let before = Instant::now();
        write(&mut s, GOAL_POSITION.address, &100i32.to_le_bytes());
        write(&mut s, GOAL_POSITION.address, &200i32.to_le_bytes());
        let first = s.take_goal_changed().expect("stamped");
        assert!(first >= before && first <= Instant::now());
        assert_eq!(s.take_goal_changed(), None);
    }

    /// A trapezoid: D counts at v counts/s and a counts/s^2 take D/v + v/a.
    #[test]
    fn a_move_follows_the_trapezoid_and_never_exceeds_the_profile_velocity() {
        let (vu, au) = (100u32, 50u32);
        let mut s = winch(vu, au);
        // The manual's acceleration time: t1 = 64 * V / A ms.
        let (v, a): (f64, f64) = (100.0 * 0.229 / 60.0 * 4096.0, 50.0 * 214.577 / 3600.0 * 4096.0);
        assert!((v / a * 1e3 - 64.0 * 100.0 / 50.0).abs() < 0.1, "t1 {}", v / a * 1e3);
        let d: f64 = 8192.0;
        write(&mut s, GOAL_POSITION.address, &8192i32.to_le_bytes());
        assert_eq!(s.table().get(MOVING_STATUS) as u8 & 0x30, moving_status::TRAPEZOIDAL);
        let expected = d / v + v / a;
        let mut t = 0.0f64;
        let mut fastest = 0i32;
        while s.table().get(MOVING) == 1 || t == 0.0 {
            s.step(1e-3);
            t += 1e-3;
            fastest = fastest.max(s.table().signed(PRESENT_VELOCITY));
            assert!(t < 10.0, "still moving at {t} s");
        }
        assert!((t - expected).abs() < 0.01, "took {t} s, {expected} s by the trapezoid");
        assert!(fastest <= vu as i32, "{fastest} > {vu}");
        assert!(fastest >= vu as i32 - 1, "cruised at {fastest}");
        assert_eq!(s.table().signed(PRESENT_POSITION), 8192);
        assert_eq!(s.table().get(MOVING_STATUS) as u8 & moving_status::IN_POSITION, moving_status::IN_POSITION);
        // A short move never reaches v: a triangle of 2 sqrt(D / a).
        write(&mut s, GOAL_POSITION.address, &8292i32.to_le_bytes());
        assert_eq!(s.table().get(MOVING_STATUS) as u8 & 0x30, moving_status::TRIANGULAR);
        let mut t = 0.0f64;
        while s.table().signed(PRESENT_POSITION) != 8292 {
            s.step(1e-3);
            t += 1e-3;
            assert!(t < 2.0);
        }
        assert!((t - 2.0 * (100.0f64 / a).sqrt()).abs() < 0.01, "{t}");
    }

    #[test]
    fn position_mode_refuses_goals_beyond_its_limits_and_extended_mode_does_not() {
        let mut s = SimServo::new(1020, 1);
        write(&mut s, TORQUE_ENABLE.address, &[1]);
        assert_eq!(error_of(&write(&mut s, GOAL_POSITION.address, &5000i32.to_le_bytes())), DATA_LIMIT_ERROR);
        assert_eq!(error_of(&write(&mut s, GOAL_POSITION.address, &4000i32.to_le_bytes())), 0);
        // EEPROM locked while torque is on.
        assert_eq!(error_of(&write(&mut s, OPERATING_MODE.address, &[EXTENDED_POSITION])), 0x07);
        write(&mut s, TORQUE_ENABLE.address, &[0]);
        assert_eq!(error_of(&write(&mut s, OPERATING_MODE.address, &[EXTENDED_POSITION])), 0);
        write(&mut s, TORQUE_ENABLE.address, &[1]);
        assert_eq!(error_of(&write(&mut s, GOAL_POSITION.address, &(-40_000i32).to_le_bytes())), 0);
        assert_eq!(error_of(&write(&mut s, GOAL_POSITION.address, &2_000_000i32.to_le_bytes())), DATA_RANGE_ERROR);
    }

    #[test]
    fn torque_on_moves_nothing_and_reboot_keeps_the_shaft_within_a_turn() {
        let mut s = winch(0, 0);
        write(&mut s, GOAL_POSITION.address, &10_000i32.to_le_bytes());
        s.step(2.0);
        assert_eq!(s.table().signed(PRESENT_POSITION), 10_000);
        s.handle(&Packet::new(1, instruction::REBOOT, vec![]));
        // 10,000 counts is 2 turns and 1808.
        assert_eq!(s.table().signed(PRESENT_POSITION), 10_000 - 2 * 4096);
        assert_eq!(s.table().get(OPERATING_MODE), u32::from(EXTENDED_POSITION), "EEPROM kept");
        assert_eq!(s.table().get(TORQUE_ENABLE), 0);
        write(&mut s, TORQUE_ENABLE.address, &[1]);
        s.step(0.5);
        assert_eq!(s.table().signed(PRESENT_POSITION), 1808);
        assert_eq!(s.table().signed(GOAL_POSITION), 1808);
    }

    #[test]
    fn overload_and_overheating_latch_turn_torque_off_and_raise_the_alert() {
        let mut s = winch(0, 0);
        s.inject_overload();
        s.step(OVERLOAD_AFTER_S * 0.9);
        assert_eq!(s.table().get(HARDWARE_ERROR_STATUS), 0);
        assert!((s.current_ma() - 2300.0).abs() < 1.0, "at its stall current: {}", s.current_ma());
        s.step(OVERLOAD_AFTER_S * 0.2);
        assert_eq!(s.table().get(HARDWARE_ERROR_STATUS) as u8, hardware_error::OVERLOAD);
        assert_eq!(s.table().get(TORQUE_ENABLE), 0);
        s.restore();
        let ping = Packet::new(1, instruction::PING, vec![]);
        assert_eq!(error_of(&s.handle(&ping)), ALERT);
        // Torque cannot come back but by a reboot.
        write(&mut s, TORQUE_ENABLE.address, &[1]);
        assert_eq!(s.table().get(TORQUE_ENABLE), 0);
        s.handle(&Packet::new(1, instruction::REBOOT, vec![]));
        assert_eq!(error_of(&s.handle(&ping)), 0);
        // Heat: 200 W more than the winding's own; above 80 C it shuts down.
        write(&mut s, TORQUE_ENABLE.address, &[1]);
        s.inject_overheating(200.0);
        let mut t = 0.0f64;
        while s.table().get(TORQUE_ENABLE) == 1 {
            s.step(0.1);
            t += 0.1;
            assert!(t < 60.0);
        }
        assert_eq!(s.table().get(HARDWARE_ERROR_STATUS) as u8, hardware_error::OVERHEATING);
        assert!(s.table().get(PRESENT_TEMPERATURE) > 80);
        // dT/dt = 200 x 3.6 / 60 = 12 K/s at first: 55 K take some 5 s.
        assert!((4.0..8.0).contains(&t), "{t}");
    }

    #[test]
    fn the_bus_watchdog_stops_it_and_locks_the_goals_until_written_0() {
        let mut s = winch(50, 20);
        write(&mut s, BUS_WATCHDOG.address, &[5]);
        write(&mut s, GOAL_POSITION.address, &100_000i32.to_le_bytes());
        s.step(0.09);
        assert_eq!(s.table().get(BUS_WATCHDOG), 5, "90 ms < 100 ms");
        let moving = s.table().signed(PRESENT_POSITION);
        assert!(moving > 0);
        s.step(0.02);
        assert_eq!(s.table().get(BUS_WATCHDOG), 0xFF);
        let stopped = s.table().signed(PRESENT_POSITION);
        s.step(0.5);
        assert_eq!(s.table().signed(PRESENT_POSITION), stopped, "stopped at once");
        assert_eq!(s.table().signed(GOAL_POSITION), stopped);
        assert_eq!(error_of(&write(&mut s, GOAL_POSITION.address, &0i32.to_le_bytes())), DATA_RANGE_ERROR);
        assert_eq!(error_of(&write(&mut s, BUS_WATCHDOG.address, &[5])), DATA_RANGE_ERROR);
        assert_eq!(error_of(&write(&mut s, BUS_WATCHDOG.address, &[0])), 0);
        assert_eq!(error_of(&write(&mut s, GOAL_POSITION.address, &0i32.to_le_bytes())), 0);
        // Instructions to any servo keep it fed.
        write(&mut s, BUS_WATCHDOG.address, &[5]);
        for _ in 0..10 {
            s.step(0.05);
            s.handle(&Packet::new(BROADCAST, instruction::PING, vec![]));
        }
        assert_eq!(s.table().get(BUS_WATCHDOG), 5);
    }

    #[test]
    fn velocity_mode_turns_a_spindle_at_its_goal_velocity() {
        let mut s = SimServo::new(1020, 2);
        write(&mut s, OPERATING_MODE.address, &[VELOCITY]);
        write(&mut s, PROFILE_ACCELERATION.address, &100u32.to_le_bytes());
        write(&mut s, TORQUE_ENABLE.address, &[1]);
        assert_eq!(error_of(&write(&mut s, GOAL_VELOCITY.address, &400i32.to_le_bytes())), DATA_LIMIT_ERROR);
        write(&mut s, GOAL_VELOCITY.address, &200i32.to_le_bytes());
        s.step(1.0);
        assert_eq!(s.table().signed(PRESENT_VELOCITY), 200);
        // 200 x 0.229 rpm = 45.8 rpm; a second at it is 0.763 turn.
        let before = s.position();
        s.step(1.0);
        assert!((s.position() - before - 45.8 / 60.0 * 4096.0).abs() < 1.0);
    }

    #[test]
    fn current_follows_the_load_and_the_ticks_wrap() {
        let mut s = winch(0, 0);
        s.set_load_ma(269.0);
        s.step(0.01);
        assert_eq!(s.table().signed(PRESENT_CURRENT), 100);
        s.set_load_ma(-538.0);
        s.step(0.01);
        assert_eq!(s.table().signed(PRESENT_CURRENT), -200);
        // 33.02 s: the tick (ms) went past 32,767 and began again at 0.
        s.step(33.0);
        let t = i64::from(s.table().get(REALTIME_TICK));
        assert!((t - (33_020 - 32_768)).abs() <= 2, "{t}");
    }
}
