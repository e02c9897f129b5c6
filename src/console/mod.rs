//! The operator console. So far: the actions an operator can ask for and the
//! key maps that bind them; the state, the screens and the event loop follow.

pub mod action;
pub mod keymap;
