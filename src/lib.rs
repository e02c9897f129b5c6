//! `tendon`: a teleoperation console for a dual-arm, cable-driven continuum robot.
//!
//! The robot model, base to screen: a [`profile`] describes the robot; [`kinematics`]
//! turns an arm's [`shape`] into frames and the pose Jacobian; [`cables`] gives the
//! nine cable lengths and their Jacobian; [`motors`] turns cable lengths into
//! encoder counts. [`cli`] is the command line on top.

pub mod cables;
pub mod cli;
pub mod console;
pub mod diagnostics;
pub mod dynamixel;
pub mod ik;
pub mod kinematics;
pub mod link;
pub mod math;
pub mod motion;
pub mod motors;
pub mod pack;
pub mod path;
pub mod profile;
pub mod record;
pub mod shape;
pub mod viewer;
