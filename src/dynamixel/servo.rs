//! How a servo answers the bus: which instruction packets it takes, which it
//! answers (its id, or its place in a sync read's list), with what, and what
//! its status return level leaves unsaid. Motion, heat and faults change its
//! table elsewhere; this is the protocol side alone, pure.

use super::packet::{BROADCAST, Packet, instruction};
use super::table::{
    BUS_WATCHDOG, FIRMWARE_VERSION, GOAL_CURRENT, GOAL_POSITION, GOAL_PWM, GOAL_VELOCITY, HARDWARE_ERROR_STATUS, ID,
    Item, MAX_POSITION_LIMIT, MIN_POSITION_LIMIT, MODEL_NUMBER, OPERATING_MODE, POSITION, PROFILE_ACCELERATION,
    PROFILE_VELOCITY, STATUS_RETURN_LEVEL, Table, VELOCITY_LIMIT,
};

/// Bit 7 of a status packet's error byte: a hardware error is latched (read
/// address 70 for which).
pub const ALERT: u8 = 0x80;
/// Error numbers of a status packet.
pub const INSTRUCTION_ERROR: u8 = 0x02;
pub const DATA_RANGE_ERROR: u8 = 0x04;
pub const DATA_LENGTH_ERROR: u8 = 0x05;
pub const DATA_LIMIT_ERROR: u8 = 0x06;

/// Bus Watchdog (98) while its error is latched: -1 (X-series manual, Bus Watchdog).
pub const WATCHDOG_ERROR: u32 = 0xFF;

/// What a servo does with an instruction packet.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Answer {
    /// Nothing goes back (not for it, a broadcast write, or its status
    /// return level says no).
    Silent,
    /// This status packet goes back.
    Status(Packet),
    /// It reboots (its answer, if any, first): its table returns to what it
    /// keeps over a power cycle, and a latched hardware error clears.
    Reboot(Option<Packet>),
    /// Its part of a fast sync read's one status packet (the bus puts the
    /// parts together, see `packet::fast_status`).
    Slot(Slot),
}

pub use super::packet::Slot;

/// The answer of the servo with `table` to `packet`.
pub fn answer(table: &mut Table, packet: &Packet) -> Answer {
    let id = table.get(ID) as u8;
    let level = table.get(STATUS_RETURN_LEVEL);
    let alert = if table.get(HARDWARE_ERROR_STATUS) != 0 { ALERT } else { 0 };
    let p = &packet.params;
    let status = |error: u8, data: &[u8]| Packet::status(id, error | alert, data);
    // A sync read names its servos: each answers for itself, broadcast or
    // not, if its status return level lets it answer reads (1 or 2).
    let sync_read = packet.instruction == instruction::SYNC_READ;
    if (sync_read || packet.instruction == instruction::FAST_SYNC_READ) && packet.id == BROADCAST {
        if p.len() < 4 || !p[4..].contains(&id) || level == 0 {
            return Answer::Silent;
        }
        let (address, length) = (u16::from_le_bytes([p[0], p[1]]), u16::from_le_bytes([p[2], p[3]]));
        let read = table.read(address, length);
        if sync_read {
            return Answer::Status(match read {
                Ok(data) => status(0, &data),
                Err(refusal) => status(refusal as u8, &[]),
            });
        }
        // A refused fast read keeps its slot's width (zeros), so that the
        // servos after it stay where the master looks for them.
        let (error, data) = match read {
            Ok(data) => (0, data),
            Err(refusal) => (refusal as u8, vec![0; usize::from(length)]),
        };
        return Answer::Slot(Slot { error: error | alert, id, data });
    }
    if packet.instruction == instruction::SYNC_WRITE && packet.id == BROADCAST {
        // Its own slice of the list, if it is in it; never an answer.
        if p.len() >= 4 {
            let length = usize::from(u16::from_le_bytes([p[2], p[3]]));
            let address = u16::from_le_bytes([p[0], p[1]]);
            if let Some(mine) = p[4..].chunks_exact(1 + length).find(|c| c[0] == id) {
                let _ = write(table, address, &mine[1..]);
            }
        }
        return Answer::Silent;
    }
    let broadcast = packet.id == BROADCAST;
    if packet.id != id && !broadcast {
        return Answer::Silent;
    }
    // Level 0 answers only ping, 1 also reads, 2 everything; a broadcast gets
    // no answer but to ping.
    let say = |s: Packet, is_read: bool| {
        if broadcast || level == 0 || (level == 1 && !is_read) { Answer::Silent } else { Answer::Status(s) }
    };
    match packet.instruction {
        instruction::PING => {
            let model = (table.get(MODEL_NUMBER) as u16).to_le_bytes();
            let firmware = table.get(FIRMWARE_VERSION) as u8;
            Answer::Status(status(0, &[model[0], model[1], firmware]))
        }
        instruction::READ if p.len() == 4 => {
            let (address, length) = (u16::from_le_bytes([p[0], p[1]]), u16::from_le_bytes([p[2], p[3]]));
            match table.read(address, length) {
                Ok(data) => say(status(0, &data), true),
                Err(refusal) => say(status(refusal as u8, &[]), true),
            }
        }
        instruction::WRITE if p.len() > 2 => {
            let address = u16::from_le_bytes([p[0], p[1]]);
            match write(table, address, &p[2..]) {
                Ok(()) => say(status(0, &[]), false),
                Err(error) => say(status(error, &[]), false),
            }
        }
        instruction::READ | instruction::WRITE => say(status(DATA_LENGTH_ERROR, &[]), false),
        instruction::REBOOT => Answer::Reboot(match say(status(0, &[]), false) {
            Answer::Status(s) => Some(s),
            _ => None,
        }),
        _ => say(status(INSTRUCTION_ERROR, &[]), false),
    }
}

/// A write from the bus: the table's access rules, then the values' rules
/// of the X-series manual; the error number of a refusal.
pub fn write(table: &mut Table, address: u16, data: &[u8]) -> Result<(), u8> {
    let mut next = table.clone();
    next.write(address, data).map_err(|refusal| refusal as u8)?;
    let (start, end) = (address, address.saturating_add(u16::try_from(data.len()).unwrap_or(u16::MAX)));
    let touched = |item: Item| item.address < end && start < item.address + item.size;
    let goals = [GOAL_PWM, GOAL_CURRENT, GOAL_VELOCITY, GOAL_POSITION];
    // Bus Watchdog(98): "the Goal Value ... will be changed to read-only-access
    // ... the Status Packet will send the Data Range Error"; 0 clears it, and
    // 1 ~ 127 are the values it takes.
    if table.get(BUS_WATCHDOG) == WATCHDOG_ERROR && goals.into_iter().any(touched) {
        return Err(DATA_RANGE_ERROR);
    }
    if touched(BUS_WATCHDOG) {
        let value = next.get(BUS_WATCHDOG);
        let clearing = table.get(BUS_WATCHDOG) != WATCHDOG_ERROR || value == 0;
        if value > 127 || !clearing {
            return Err(DATA_RANGE_ERROR);
        }
    }
    // Profile Velocity(112), Profile Acceleration(108): 0 ~ 32767.
    for item in [PROFILE_VELOCITY, PROFILE_ACCELERATION] {
        if touched(item) && next.get(item) > 32767 {
            return Err(DATA_RANGE_ERROR);
        }
    }
    // Goal Position(116): within the position limits in position mode (3);
    // +-1,048,575 (256 turns) in the extended modes, where the limits are
    // not used. Goal Velocity(104): within +-Velocity Limit(44).
    if touched(GOAL_POSITION) {
        let goal = i64::from(next.signed(GOAL_POSITION));
        if next.get(OPERATING_MODE) == u32::from(POSITION) {
            let (min, max) = (i64::from(next.signed(MIN_POSITION_LIMIT)), i64::from(next.signed(MAX_POSITION_LIMIT)));
            if goal < min || goal > max {
                return Err(DATA_LIMIT_ERROR);
            }
        } else if goal.abs() > 1_048_575 {
            return Err(DATA_RANGE_ERROR);
        }
    }
    if touched(GOAL_VELOCITY) && i64::from(next.signed(GOAL_VELOCITY)).abs() > i64::from(next.get(VELOCITY_LIMIT)) {
        return Err(DATA_LIMIT_ERROR);
    }
    *table = next;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamixel::table::{GOAL_POSITION, PRESENT_POSITION, TORQUE_ENABLE};

    fn servo(id: u8) -> Table {
        let mut t = Table::new(1030, id);
        t.set(FIRMWARE_VERSION, 38);
        t
    }

    /// The manual's examples, from the servo's side: the bytes it answers.
    #[test]
    fn servos_answer_the_manuals_examples_with_its_bytes() {
        let mut one = servo(1);
        let mut two = servo(2);
        let ping = Packet::new(1, instruction::PING, vec![]);
        let Answer::Status(s) = answer(&mut one, &ping) else { panic!("a ping is answered") };
        assert_eq!(s.encode(), [0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x07, 0x00, 0x55, 0x00, 0x06, 0x04, 0x26, 0x65, 0x5D]);
        assert_eq!(answer(&mut two, &ping), Answer::Silent, "not its id");
        // Sync read of present position: 166 from id 1, 2079 from id 2.
        one.set(PRESENT_POSITION, 166);
        two.set(PRESENT_POSITION, 2079);
        let read = Packet::new(BROADCAST, instruction::SYNC_READ, vec![0x84, 0, 4, 0, 1, 2]);
        let Answer::Status(s) = answer(&mut two, &read) else { panic!("in the list") };
        assert_eq!(
            s.encode(),
            [0xFF, 0xFF, 0xFD, 0x00, 0x02, 0x08, 0x00, 0x55, 0x00, 0x1F, 0x08, 0x00, 0x00, 0xBA, 0xBE]
        );
        assert_eq!(answer(&mut servo(3), &read), Answer::Silent, "not in the list");
        // Sync write of 150 and 170: each takes its own, none answers.
        let write =
            Packet::new(BROADCAST, instruction::SYNC_WRITE, vec![0x74, 0, 4, 0, 1, 0x96, 0, 0, 0, 2, 0xAA, 0, 0, 0]);
        assert_eq!(answer(&mut one, &write), Answer::Silent);
        assert_eq!(answer(&mut two, &write), Answer::Silent);
        assert_eq!((one.get(GOAL_POSITION), two.get(GOAL_POSITION)), (150, 170));
    }

    #[test]
    fn refusals_the_status_level_and_the_alert_are_the_servos() {
        let mut t = servo(4);
        let write = |address: u16, data: &[u8]| {
            let mut p = address.to_le_bytes().to_vec();
            p.extend_from_slice(data);
            Packet::new(4, instruction::WRITE, p)
        };
        let error_of = |a: Answer| match a {
            Answer::Status(s) => s.params[0],
            other => panic!("{other:?}"),
        };
        assert_eq!(error_of(answer(&mut t, &write(PRESENT_POSITION.address, &[0; 4]))), 0x07);
        assert_eq!(error_of(answer(&mut t, &Packet::new(4, 0x42, vec![]))), INSTRUCTION_ERROR);
        // A latched hardware error raises the alert bit on every answer.
        t.set(HARDWARE_ERROR_STATUS, 0x20);
        assert_eq!(error_of(answer(&mut t, &write(TORQUE_ENABLE.address, &[0]))), ALERT);
        // Level 1: reads answered, writes not; level 0: only ping.
        t.set(STATUS_RETURN_LEVEL, 1);
        assert_eq!(answer(&mut t, &write(TORQUE_ENABLE.address, &[0])), Answer::Silent);
        assert!(matches!(answer(&mut t, &Packet::new(4, instruction::READ, vec![0x84, 0, 4, 0])), Answer::Status(_)));
        t.set(STATUS_RETURN_LEVEL, 0);
        assert_eq!(answer(&mut t, &Packet::new(4, instruction::READ, vec![0x84, 0, 4, 0])), Answer::Silent);
        assert!(matches!(answer(&mut t, &Packet::new(4, instruction::PING, vec![])), Answer::Status(_)));
        // A broadcast write is done, and not answered.
        t.set(STATUS_RETURN_LEVEL, 2);
        let mut all = write(GOAL_POSITION.address, &[1, 0, 0, 0]);
        all.id = BROADCAST;
        assert_eq!(answer(&mut t, &all), Answer::Silent);
        assert_eq!(t.get(GOAL_POSITION), 1);
        assert!(matches!(answer(&mut t, &Packet::new(4, instruction::REBOOT, vec![])), Answer::Reboot(Some(_))));
    }
}
