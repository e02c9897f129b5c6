//! The control table of an X-series servo (XM430, XL430, XM540 share this
//! layout): what each address holds, how wide it is, whether it may be
//! written, and the rules a servo answers reads and writes by. A simulated
//! servo keeps its state here, and the pack's backend names its addresses from
//! here, so that both read the one table of the manual.

/// Where an item is, how many bytes, and who may write it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Item {
    pub name: &'static str,
    pub address: u16,
    pub size: u16,
    pub writable: bool,
    /// In the EEPROM area: written only while torque is off.
    pub eeprom: bool,
}

const fn item(name: &'static str, address: u16, size: u16, writable: bool) -> Item {
    Item { name, address, size, writable, eeprom: address < TORQUE_ENABLE.address }
}

pub const MODEL_NUMBER: Item = item("model number", 0, 2, false);
pub const FIRMWARE_VERSION: Item = item("firmware version", 6, 1, false);
pub const ID: Item = item("id", 7, 1, true);
pub const BAUD_RATE: Item = item("baud rate", 8, 1, true);
/// In units of 2 us.
pub const RETURN_DELAY_TIME: Item = item("return delay time", 9, 1, true);
pub const DRIVE_MODE: Item = item("drive mode", 10, 1, true);
pub const OPERATING_MODE: Item = item("operating mode", 11, 1, true);
pub const HOMING_OFFSET: Item = item("homing offset", 20, 4, true);
/// In units of 0.229 rpm: Moving (122) is 1 above it.
pub const MOVING_THRESHOLD: Item = item("moving threshold", 24, 4, true);
pub const TEMPERATURE_LIMIT: Item = item("temperature limit", 31, 1, true);
/// In units of 0.1 V.
pub const MAX_VOLTAGE_LIMIT: Item = item("max voltage limit", 32, 2, true);
pub const MIN_VOLTAGE_LIMIT: Item = item("min voltage limit", 34, 2, true);
pub const PWM_LIMIT: Item = item("pwm limit", 36, 2, true);
/// In units of about 2.69 mA (XM430).
pub const CURRENT_LIMIT: Item = item("current limit", 38, 2, true);
pub const ACCELERATION_LIMIT: Item = item("acceleration limit", 40, 4, true);
pub const VELOCITY_LIMIT: Item = item("velocity limit", 44, 4, true);
pub const MAX_POSITION_LIMIT: Item = item("max position limit", 48, 4, true);
pub const MIN_POSITION_LIMIT: Item = item("min position limit", 52, 4, true);
pub const SHUTDOWN: Item = item("shutdown", 63, 1, true);
pub const TORQUE_ENABLE: Item = Item { name: "torque enable", address: 64, size: 1, writable: true, eeprom: false };
pub const LED: Item = item("led", 65, 1, true);
pub const STATUS_RETURN_LEVEL: Item = item("status return level", 68, 1, true);
pub const REGISTERED_INSTRUCTION: Item = item("registered instruction", 69, 1, false);
pub const HARDWARE_ERROR_STATUS: Item = item("hardware error status", 70, 1, false);
pub const VELOCITY_P_GAIN: Item = item("velocity p gain", 78, 2, true);
pub const POSITION_P_GAIN: Item = item("position p gain", 84, 2, true);
/// In units of 20 ms; 0 is off.
pub const BUS_WATCHDOG: Item = item("bus watchdog", 98, 1, true);
pub const GOAL_PWM: Item = item("goal pwm", 100, 2, true);
pub const GOAL_CURRENT: Item = item("goal current", 102, 2, true);
/// In units of 0.229 rpm.
pub const GOAL_VELOCITY: Item = item("goal velocity", 104, 4, true);
/// In units of 214.577 rev/min^2; 0 is unlimited.
pub const PROFILE_ACCELERATION: Item = item("profile acceleration", 108, 4, true);
/// In units of 0.229 rpm; 0 is unlimited.
pub const PROFILE_VELOCITY: Item = item("profile velocity", 112, 4, true);
pub const GOAL_POSITION: Item = item("goal position", 116, 4, true);
pub const REALTIME_TICK: Item = item("realtime tick", 120, 2, false);
pub const MOVING: Item = item("moving", 122, 1, false);
pub const MOVING_STATUS: Item = item("moving status", 123, 1, false);
pub const PRESENT_PWM: Item = item("present pwm", 124, 2, false);
pub const PRESENT_CURRENT: Item = item("present current", 126, 2, false);
pub const PRESENT_VELOCITY: Item = item("present velocity", 128, 4, false);
pub const PRESENT_POSITION: Item = item("present position", 132, 4, false);
pub const VELOCITY_TRAJECTORY: Item = item("velocity trajectory", 136, 4, false);
pub const POSITION_TRAJECTORY: Item = item("position trajectory", 140, 4, false);
pub const PRESENT_INPUT_VOLTAGE: Item = item("present input voltage", 144, 2, false);
pub const PRESENT_TEMPERATURE: Item = item("present temperature", 146, 1, false);

/// Every item the simulation keeps, in address order.
pub const ITEMS: [Item; 44] = [
    MODEL_NUMBER,
    FIRMWARE_VERSION,
    ID,
    BAUD_RATE,
    RETURN_DELAY_TIME,
    DRIVE_MODE,
    OPERATING_MODE,
    HOMING_OFFSET,
    MOVING_THRESHOLD,
    TEMPERATURE_LIMIT,
    MAX_VOLTAGE_LIMIT,
    MIN_VOLTAGE_LIMIT,
    PWM_LIMIT,
    CURRENT_LIMIT,
    ACCELERATION_LIMIT,
    VELOCITY_LIMIT,
    MAX_POSITION_LIMIT,
    MIN_POSITION_LIMIT,
    SHUTDOWN,
    TORQUE_ENABLE,
    LED,
    STATUS_RETURN_LEVEL,
    REGISTERED_INSTRUCTION,
    HARDWARE_ERROR_STATUS,
    VELOCITY_P_GAIN,
    POSITION_P_GAIN,
    BUS_WATCHDOG,
    GOAL_PWM,
    GOAL_CURRENT,
    GOAL_VELOCITY,
    PROFILE_ACCELERATION,
    PROFILE_VELOCITY,
    GOAL_POSITION,
    REALTIME_TICK,
    MOVING,
    MOVING_STATUS,
    PRESENT_PWM,
    PRESENT_CURRENT,
    PRESENT_VELOCITY,
    PRESENT_POSITION,
    VELOCITY_TRAJECTORY,
    POSITION_TRAJECTORY,
    PRESENT_INPUT_VOLTAGE,
    PRESENT_TEMPERATURE,
];

/// Operating mode 3: position, one turn within the position limits (the factory mode).
pub const POSITION: u8 = 3;
/// Operating mode 4: extended position, multi-turn (a winch).
pub const EXTENDED_POSITION: u8 = 4;
/// Operating mode 1: velocity (a spindle on a servo).
pub const VELOCITY: u8 = 1;

/// Hardware error status bits (address 70), as the manual names them.
pub mod hardware_error {
    pub const INPUT_VOLTAGE: u8 = 1 << 0;
    pub const OVERHEATING: u8 = 1 << 2;
    pub const MOTOR_ENCODER: u8 = 1 << 3;
    pub const ELECTRICAL_SHOCK: u8 = 1 << 4;
    pub const OVERLOAD: u8 = 1 << 5;
}

/// The error number a status packet carries for a refused access.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    /// 0x05: a write that covers part of an item.
    DataLength = 0x05,
    /// 0x07: an address that holds nothing, a read-only item, or the EEPROM
    /// area while torque is on.
    Access = 0x07,
}

/// The bytes of one servo's control table.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Table {
    bytes: Vec<u8>,
}

/// The manual's initial values (XM430-W350) that are not 0.
const FACTORY: [(Item, u32); 18] = [
    (BAUD_RATE, 1),
    (RETURN_DELAY_TIME, 250),
    (OPERATING_MODE, 3),
    (MOVING_THRESHOLD, 10),
    (TEMPERATURE_LIMIT, 80),
    (MAX_VOLTAGE_LIMIT, 160),
    (MIN_VOLTAGE_LIMIT, 95),
    (PWM_LIMIT, 885),
    (CURRENT_LIMIT, 1193),
    (ACCELERATION_LIMIT, 32767),
    (VELOCITY_LIMIT, 350),
    (MAX_POSITION_LIMIT, 4095),
    (SHUTDOWN, 52),
    (STATUS_RETURN_LEVEL, 2),
    (VELOCITY_P_GAIN, 100),
    (POSITION_P_GAIN, 800),
    // "-" in the manual: the opmode note resets them to the PWM and current limits.
    (GOAL_PWM, 885),
    (GOAL_CURRENT, 1193),
];

/// The table's extent: the last item's end.
const SIZE: usize = 147;

impl Table {
    /// A servo as it leaves the factory (the manual's initial values), with
    /// `id` and `model` set.
    pub fn new(model: u16, id: u8) -> Table {
        let mut table = Table { bytes: vec![0; SIZE] };
        table.set(MODEL_NUMBER, u32::from(model));
        table.set(ID, u32::from(id));
        for (item, value) in FACTORY {
            table.set(item, value);
        }
        table
    }

    /// The table a reboot leaves: what the EEPROM area keeps, and the RAM
    /// area's initial values (torque off, no hardware error).
    pub fn rebooted(&self) -> Table {
        let mut table = Table::new(self.get(MODEL_NUMBER) as u16, self.get(ID) as u8);
        let eeprom = usize::from(TORQUE_ENABLE.address);
        table.bytes[..eeprom].copy_from_slice(&self.bytes[..eeprom]);
        table
    }

    /// An item's value, little-endian, sign-extended from its width (positions
    /// and velocities are signed).
    pub fn signed(&self, item: Item) -> i32 {
        let raw = self.get(item);
        match item.size {
            1 => i32::from(raw as u8 as i8),
            2 => i32::from(raw as u16 as i16),
            _ => raw as i32,
        }
    }

    /// An item's value, little-endian, unsigned.
    pub fn get(&self, item: Item) -> u32 {
        let at = usize::from(item.address);
        self.bytes[at..at + usize::from(item.size)].iter().rev().fold(0, |v, &b| (v << 8) | u32::from(b))
    }

    /// Set an item as the servo itself does (present values, errors): no
    /// access rule applies.
    pub fn set(&mut self, item: Item, value: u32) {
        let at = usize::from(item.address);
        for (i, b) in self.bytes[at..at + usize::from(item.size)].iter_mut().enumerate() {
            *b = (value >> (8 * i)) as u8;
        }
    }

    /// A read from the bus: `length` bytes from `address`. Gaps between items
    /// read as 0; a range that holds no item at all is refused.
    pub fn read(&self, address: u16, length: u16) -> Result<Vec<u8>, Refusal> {
        let (start, end) = (usize::from(address), usize::from(address) + usize::from(length));
        if length == 0 || end > SIZE || !ITEMS.iter().any(|i| overlaps(i, start, end)) {
            return Err(Refusal::Access);
        }
        Ok(self.bytes[start..end].to_vec())
    }

    /// A write from the bus: every item it touches must be writable (and, in
    /// the EEPROM area, torque off), and written whole.
    pub fn write(&mut self, address: u16, data: &[u8]) -> Result<(), Refusal> {
        let (start, end) = (usize::from(address), usize::from(address) + data.len());
        let touched: Vec<&Item> = ITEMS.iter().filter(|i| overlaps(i, start, end)).collect();
        if data.is_empty() || end > SIZE || touched.is_empty() {
            return Err(Refusal::Access);
        }
        let torque = self.get(TORQUE_ENABLE) != 0;
        for i in &touched {
            if !i.writable || (i.eeprom && torque) {
                return Err(Refusal::Access);
            }
            let (a, b) = (usize::from(i.address), usize::from(i.address + i.size));
            if a < start || b > end {
                return Err(Refusal::DataLength);
            }
        }
        self.bytes[start..end].copy_from_slice(data);
        Ok(())
    }
}

fn overlaps(item: &Item, start: usize, end: usize) -> bool {
    let (a, b) = (usize::from(item.address), usize::from(item.address + item.size));
    a < end && start < b
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn items_are_in_order_do_not_overlap_and_fit_the_table() {
        assert!(ITEMS.windows(2).all(|w| w[0].address < w[1].address));
        for (i, a) in ITEMS.iter().enumerate() {
            assert!(usize::from(a.address + a.size) <= SIZE, "{}", a.name);
            for b in &ITEMS[i + 1..] {
                assert!(!overlaps(a, usize::from(b.address), usize::from(b.address + b.size)), "{} {}", a.name, b.name);
            }
        }
    }

    #[test]
    fn a_new_servo_reads_as_the_manual_says_and_values_are_little_endian() {
        let t = Table::new(1020, 5);
        // The manual's read example: model number 1020 is 0xFC 0x03.
        assert_eq!(t.read(0, 2), Ok(vec![0xFC, 0x03]));
        assert_eq!(t.get(ID), 5);
        assert_eq!(t.get(RETURN_DELAY_TIME), 250);
        assert_eq!(t.get(OPERATING_MODE), 3);
        let mut t = t;
        t.set(PRESENT_POSITION, (-2i32) as u32);
        assert_eq!(t.read(132, 4), Ok(vec![0xFE, 0xFF, 0xFF, 0xFF]));
        assert_eq!(t.signed(PRESENT_POSITION), -2);
        t.set(PRESENT_CURRENT, (-100i32) as u32);
        assert_eq!(t.signed(PRESENT_CURRENT), -100);
        // A block read across the present values, gaps included.
        assert_eq!(t.read(122, 25).map(|b| b.len()), Ok(25));
        assert_eq!(t.read(147, 4), Err(Refusal::Access), "beyond the table");
        assert_eq!(t.read(14, 4), Err(Refusal::Access), "holds nothing");
    }

    #[test]
    fn writes_follow_the_servos_rules() {
        let mut t = Table::new(1020, 1);
        assert_eq!(t.write(OPERATING_MODE.address, &[EXTENDED_POSITION]), Ok(()));
        assert_eq!(t.write(PRESENT_POSITION.address, &[0, 0, 0, 0]), Err(Refusal::Access), "read only");
        assert_eq!(t.write(GOAL_POSITION.address, &[0, 2]), Err(Refusal::DataLength), "half an item");
        assert_eq!(t.write(TORQUE_ENABLE.address, &[1]), Ok(()));
        // Torque on: the EEPROM area is locked, the RAM area is not.
        assert_eq!(t.write(OPERATING_MODE.address, &[3]), Err(Refusal::Access));
        assert_eq!(t.write(GOAL_POSITION.address, &[0x00, 0x02, 0, 0]), Ok(()));
        assert_eq!(t.get(GOAL_POSITION), 512);
        assert_eq!(t.get(OPERATING_MODE), u32::from(EXTENDED_POSITION));
    }
}
