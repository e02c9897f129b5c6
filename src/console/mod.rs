//! The operator console. So far: the actions an operator can ask for, the key
//! maps that bind them, and the state that actions and telemetry change (with the
//! rate-limited setpoint stream derived from it). The screens and the terminal
//! event loop follow.

pub mod action;
pub mod arming;
pub mod commands;
pub mod input;
pub mod keymap;
pub mod metronome;
pub mod replay;
pub mod run;
pub mod said;
pub mod sequence;
pub mod shared;
pub mod state;
pub mod tools;
pub mod view;
pub mod watch;
