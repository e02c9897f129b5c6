//! DYNAMIXEL Protocol 2.0, the bus most lab-built tendon-driven robots drive
//! their winches with (issue "Real actuators"): so far its packets, the
//! X-series control table, how a servo answers the bus, and how long a
//! bus cycle takes.

pub mod budget;
pub mod models;
pub mod packet;
pub mod servo;
pub mod table;
