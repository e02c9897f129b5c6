//! What the pack's state machine needs of the motors, whatever drives them: a
//! simulation (`sim`), DYNAMIXEL servos on a Protocol 2.0 bus (`dynamixel`),
//! and later a CANopen or EtherCAT master. The pack keeps the link, the
//! session, the watchdog and the state machine; a bus keeps the motors.
//!
//! Every call is quick: a bus that talks to hardware runs its own cycle on its
//! own thread and these calls hand it goals and take its latest readings.

use crate::link::protocol::{MOTORS, MotorReport};

pub trait Bus: Send {
    /// Advance to pack time `now` (s): a simulation steps its physics, a real
    /// bus takes in what its cycle has read since.
    fn step(&mut self, now: f64);

    /// Why arming must be refused now, in words for the pack's log (servos not
    /// all found, or not as the profile names them); `None` when it may arm.
    fn not_ready(&self) -> Option<String>;

    /// Whether the motors' positions need a set zero before the first enable
    /// (servos that lose their turns over a restart).
    fn needs_zero(&self) -> bool {
        false
    }

    /// Torque on, every motor holding where it is: arming moves nothing.
    fn enable(&mut self);

    /// Move towards these targets (wire counts). A target outside a motor's
    /// travel is refused and flagged `SETPOINT_OUT_OF_RANGE` on that motor.
    fn set_targets(&mut self, targets: &[i32; MOTORS]);

    /// Come to rest as soon as the acceleration limits allow, and stay there.
    fn hold(&mut self);

    /// Brake every enabled motor to rest at its acceleration limit.
    fn quick_stop(&mut self);

    /// Torque off: a motor with a fault latched shows *fault*, the others
    /// *disabled*.
    fn release(&mut self);

    /// Flag these error bits on every motor (the pack's watchdog).
    fn flag(&mut self, bits: u16);

    /// Whether any motor has a fault latched.
    fn faulted(&self) -> bool;

    /// Whether a fault's cause is still present on any motor (a hot winding,
    /// a servo that does not answer): a clear must then be refused.
    fn cause_present(&self) -> bool;

    /// Clear every latched fault (a servo is rebooted); whether all cleared.
    fn clear(&mut self) -> bool;

    /// Where each motor is becomes its zero; false if it cannot be taken now
    /// (a motor whose position is not known).
    fn set_zero(&mut self) -> bool;

    /// Whether every motor is at rest.
    fn at_rest(&self) -> bool;

    /// Spin the spindle towards `rpm` (0 stops it), and its present speed.
    fn set_spindle(&mut self, rpm: f64);
    fn spindle_rpm(&self) -> f64;

    /// Each motor's record for telemetry, now.
    fn reports(&mut self) -> [MotorReport; MOTORS];

    /// Torque off at once, whatever the state: the pack is exiting.
    fn shut_down(&mut self) {
        self.release();
    }
}
