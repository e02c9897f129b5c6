//! Key bindings from TOML: keys written as a person would (`ctrl-c`, `shift-up`,
//! `pgdn`, `space`, `?`), each bound to one action. A keymap with an unknown
//! key or action, a key bound twice, or no key for `stop` is refused with the
//! file, the line and what is wrong.

use super::action::Action;
use crossterm::event::{KeyCode, KeyEvent, KeyModifiers};
use std::collections::BTreeMap;
use std::fmt;
use std::str::FromStr;
use toml::Spanned;
use toml::de::{DeTable, DeValue};

pub const DEFAULT_NAME: &str = "built-in copy of keymaps/default.toml";
pub const DEFAULT_TEXT: &str = include_str!("../../keymaps/default.toml");

/// A key with its modifiers, in one normal form: a letter typed with shift is
/// `shift-a` (not `A`), and other characters carry no shift (`?`, not `shift-/`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Key {
    code: KeyName,
    ctrl: bool,
    alt: bool,
    shift: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
enum KeyName {
    Char(char),
    Up,
    Down,
    Left,
    Right,
    PageUp,
    PageDown,
    Home,
    End,
    Insert,
    Delete,
    Backspace,
    Tab,
    Enter,
    Esc,
    F(u8),
}

const NAMES: [(&str, KeyName); 21] = [
    ("up", KeyName::Up),
    ("down", KeyName::Down),
    ("left", KeyName::Left),
    ("right", KeyName::Right),
    ("pgup", KeyName::PageUp),
    ("pageup", KeyName::PageUp),
    ("pgdn", KeyName::PageDown),
    ("pagedown", KeyName::PageDown),
    ("home", KeyName::Home),
    ("end", KeyName::End),
    ("ins", KeyName::Insert),
    ("insert", KeyName::Insert),
    ("del", KeyName::Delete),
    ("delete", KeyName::Delete),
    ("backspace", KeyName::Backspace),
    ("tab", KeyName::Tab),
    ("enter", KeyName::Enter),
    ("return", KeyName::Enter),
    ("esc", KeyName::Esc),
    ("escape", KeyName::Esc),
    ("space", KeyName::Char(' ')),
];

impl Key {
    /// A letter with no modifier: what a stray hand or pasted text presses.
    pub fn is_plain_lowercase(&self) -> bool {
        matches!(self.code, KeyName::Char(c) if c.is_ascii_lowercase()) && !self.ctrl && !self.alt && !self.shift
    }

    /// The letter of a capital (`shift-g`: `g`), with no ctrl or alt.
    pub fn shifted_letter(&self) -> Option<char> {
        match self.code {
            KeyName::Char(c) if c.is_ascii_lowercase() && self.shift && !self.ctrl && !self.alt => Some(c),
            _ => None,
        }
    }

    /// A plain character key (`g`).
    pub fn letter(c: char) -> Key {
        Key::normal(KeyName::Char(c), false, false, false)
    }

    /// Whether the key types a character (the file prompt takes it as text).
    pub fn is_printable(&self) -> bool {
        matches!(self.code, KeyName::Char(_)) && !self.ctrl && !self.alt
    }

    fn normal(code: KeyName, ctrl: bool, alt: bool, shift: bool) -> Key {
        match code {
            KeyName::Char(c) if c.is_ascii_uppercase() => {
                Key { code: KeyName::Char(c.to_ascii_lowercase()), ctrl, alt, shift: true }
            }
            KeyName::Char(c) if !c.is_ascii_alphabetic() => Key { code, ctrl, alt, shift: false },
            _ => Key { code, ctrl, alt, shift },
        }
    }

    /// The key a terminal event stands for (`None` for keys no keymap can name).
    pub fn from_event(event: &KeyEvent) -> Option<Key> {
        let m = event.modifiers;
        let code = match event.code {
            KeyCode::Char(c) => KeyName::Char(c),
            KeyCode::Up => KeyName::Up,
            KeyCode::Down => KeyName::Down,
            KeyCode::Left => KeyName::Left,
            KeyCode::Right => KeyName::Right,
            KeyCode::PageUp => KeyName::PageUp,
            KeyCode::PageDown => KeyName::PageDown,
            KeyCode::Home => KeyName::Home,
            KeyCode::End => KeyName::End,
            KeyCode::Insert => KeyName::Insert,
            KeyCode::Delete => KeyName::Delete,
            KeyCode::Backspace => KeyName::Backspace,
            KeyCode::Tab => KeyName::Tab,
            KeyCode::BackTab => return Some(Key::normal(KeyName::Tab, false, false, true)),
            KeyCode::Enter => KeyName::Enter,
            KeyCode::Esc => KeyName::Esc,
            KeyCode::F(n) if (1..=24).contains(&n) => KeyName::F(n),
            _ => return None,
        };
        Some(Key::normal(
            code,
            m.contains(KeyModifiers::CONTROL),
            m.contains(KeyModifiers::ALT),
            m.contains(KeyModifiers::SHIFT),
        ))
    }
}

impl FromStr for Key {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        if text.is_empty() {
            return Err("an empty key name".into());
        }
        let (mut ctrl, mut alt, mut shift) = (false, false, false);
        let mut rest = text;
        // "-" alone, or a modifier followed by "-" ("ctrl--"), is the minus key.
        loop {
            let lower = rest.to_ascii_lowercase();
            let (flag, len) = if lower.starts_with("ctrl-") {
                (&mut ctrl, 5)
            } else if lower.starts_with("alt-") {
                (&mut alt, 4)
            } else if lower.starts_with("shift-") {
                (&mut shift, 6)
            } else {
                break;
            };
            if rest.len() == len {
                break;
            }
            if *flag {
                return Err(format!("\"{text}\" repeats a modifier"));
            }
            *flag = true;
            rest = &rest[len..];
        }
        let mut chars = rest.chars();
        let code = match (chars.next(), chars.next()) {
            (Some(c), None) if !c.is_control() => KeyName::Char(c),
            _ => {
                let lower = rest.to_ascii_lowercase();
                if let Some((_, k)) = NAMES.iter().find(|(n, _)| *n == lower) {
                    *k
                } else if let Some(n) =
                    lower.strip_prefix('f').and_then(|d| d.parse::<u8>().ok()).filter(|n| (1..=24).contains(n))
                {
                    KeyName::F(n)
                } else {
                    return Err(format!(
                        "\"{text}\" is not a key; write a character (a, ?, 5), a name (up, down, left, right, pgup, pgdn, home, end, ins, del, backspace, tab, enter, esc, space, f1-f24), with ctrl-, alt- or shift- before it"
                    ));
                }
            }
        };
        Ok(Key::normal(code, ctrl, alt, shift))
    }
}

impl fmt::Display for Key {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.ctrl {
            write!(f, "ctrl-")?;
        }
        if self.alt {
            write!(f, "alt-")?;
        }
        if self.shift {
            write!(f, "shift-")?;
        }
        match self.code {
            KeyName::Char(' ') => write!(f, "space"),
            KeyName::Char(c) => write!(f, "{c}"),
            KeyName::F(n) => write!(f, "f{n}"),
            other => {
                let name = NAMES.iter().find(|(_, k)| *k == other).map_or("?", |(n, _)| n);
                write!(f, "{name}")
            }
        }
    }
}

/// A keymap that could not be used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum KeymapError {
    #[error("cannot read keymap {path}: {reason}; check the path, or leave out --keymap to use the built-in one")]
    Read { path: String, reason: String },
    #[error("{}", .problems.join("\n"))]
    Invalid { problems: Vec<String> },
}

/// Keys to actions.
#[derive(Debug, Clone)]
pub struct Keymap {
    pub name: String,
    pub source: String,
    bindings: BTreeMap<Key, Action>,
    /// Where each key was bound (file:line:column), for warnings.
    places: BTreeMap<Key, String>,
}

impl Keymap {
    pub fn builtin() -> Result<Keymap, KeymapError> {
        Keymap::from_toml(DEFAULT_TEXT, DEFAULT_NAME)
    }

    pub fn load(path: &std::path::Path) -> Result<Keymap, KeymapError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path)
            .map_err(|e| KeymapError::Read { path: shown.clone(), reason: e.to_string() })?;
        Keymap::from_toml(&text, &shown)
    }

    /// Read a keymap: `name = "..."` and a `[bindings]` table of `"key" = "action"`.
    pub fn from_toml(text: &str, source: &str) -> Result<Keymap, KeymapError> {
        let at = |span: std::ops::Range<usize>| {
            let (line, column) = crate::profile::line_column(text, span.start);
            format!("{source}:{line}:{column}")
        };
        let table = DeTable::parse(text).map_err(|e| {
            let place = e.span().map_or_else(|| source.to_string(), &at);
            KeymapError::Invalid { problems: vec![format!("{place}: {}", e.message().trim())] }
        })?;
        let mut problems = Vec::new();
        let mut name = String::new();
        let mut bindings: BTreeMap<Key, Action> = BTreeMap::new();
        let mut written: BTreeMap<Key, String> = BTreeMap::new();
        let mut places = BTreeMap::new();
        for (key, value) in table.get_ref() {
            match (key.get_ref().as_ref(), value.get_ref()) {
                ("name", DeValue::String(s)) => name = s.to_string(),
                ("bindings", DeValue::Table(t)) => {
                    // In file order, so that "bound twice" names the later line.
                    let mut entries: Vec<_> = t.iter().collect();
                    entries.sort_by_key(|(k, _)| k.span().start);
                    for (k, v) in entries {
                        if let Some(key) = bind(k, v, &at, &mut bindings, &mut written, &mut problems) {
                            places.insert(key, at(k.span()));
                        }
                    }
                }
                (other, _) => problems.push(format!(
                    "{}: unknown field `{other}`; a keymap has `name` and a [bindings] table",
                    at(key.span())
                )),
            }
        }
        if !bindings.values().any(|a| *a == Action::Stop) {
            problems.push(format!(
                "{source}: no key is bound to `stop`; bind one (the default is space): stop cannot be unbound"
            ));
        }
        if problems.is_empty() {
            Ok(Keymap { name, source: source.to_string(), bindings, places })
        } else {
            Err(KeymapError::Invalid { problems })
        }
    }

    /// The action a key event asks for.
    pub fn action(&self, event: &KeyEvent) -> Option<Action> {
        Key::from_event(event).and_then(|k| self.bindings.get(&k).copied())
    }

    /// The action bound to `key`.
    pub fn binding(&self, key: &Key) -> Option<Action> {
        self.bindings.get(key).copied()
    }

    /// The keys bound to `action`, as written in help.
    pub fn keys_for(&self, action: Action) -> Vec<Key> {
        self.bindings.iter().filter(|(_, a)| **a == action).map(|(k, _)| *k).collect()
    }

    /// Bindings that load but are unwise: an action that arms, moves or
    /// re-references the robot on a plain lowercase letter.
    pub fn warnings(&self) -> Vec<String> {
        self.bindings
            .iter()
            .filter(|(k, a)| a.is_dangerous() && k.is_plain_lowercase())
            .map(|(k, a)| {
                let place = self.places.get(k).map_or(self.source.as_str(), String::as_str);
                format!(
                    "{place}: warning: `{}` is bound to \"{k}\", a lowercase letter that a stray hand or pasted \
                     text presses; bind it to a capital (\"shift-{k}\") or a ctrl key",
                    a.name()
                )
            })
            .collect()
    }

    pub fn len(&self) -> usize {
        self.bindings.len()
    }

    pub fn is_empty(&self) -> bool {
        self.bindings.is_empty()
    }
}

fn bind(
    k: &Spanned<std::borrow::Cow<'_, str>>,
    v: &Spanned<DeValue<'_>>,
    at: &dyn Fn(std::ops::Range<usize>) -> String,
    bindings: &mut BTreeMap<Key, Action>,
    written: &mut BTreeMap<Key, String>,
    problems: &mut Vec<String>,
) -> Option<Key> {
    let key = match k.get_ref().parse::<Key>() {
        Ok(key) => key,
        Err(e) => {
            problems.push(format!("{}: {e}", at(k.span())));
            return None;
        }
    };
    let Some(action_name) = v.get_ref().as_str() else {
        problems.push(format!("{}: the action for \"{}\" must be a name in quotes", at(v.span()), k.get_ref()));
        return None;
    };
    let Some(action) = Action::from_name(action_name) else {
        let known: Vec<&str> = Action::ALL.iter().map(|a| a.name()).collect();
        problems.push(format!(
            "{}: unknown action \"{action_name}\"; the actions are {}",
            at(v.span()),
            known.join(", ")
        ));
        return None;
    };
    if let Some(first) = written.get(&key) {
        problems.push(format!(
            "{}: \"{}\" is the same key as \"{first}\", already bound to `{}`; a key can do one thing",
            at(k.span()),
            k.get_ref(),
            bindings.get(&key).map_or("?", |a| a.name())
        ));
        return None;
    }
    written.insert(key, k.get_ref().to_string());
    bindings.insert(key, action);
    Some(key)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crossterm::event::KeyEventKind;

    fn event(code: KeyCode, modifiers: KeyModifiers) -> KeyEvent {
        KeyEvent { code, modifiers, kind: KeyEventKind::Press, state: crossterm::event::KeyEventState::NONE }
    }

    #[test]
    fn keys_parse_as_a_person_writes_them_and_print_back() {
        for (text, shown) in [
            ("ctrl-c", "ctrl-c"),
            ("shift-up", "shift-up"),
            ("pgdn", "pgdn"),
            ("PageDown", "pgdn"),
            ("space", "space"),
            ("?", "?"),
            ("A", "shift-a"),
            ("-", "-"),
            ("ctrl--", "ctrl--"),
            ("f5", "f5"),
            ("alt-shift-x", "alt-shift-x"),
        ] {
            let key: Key = text.parse().unwrap_or_else(|e| panic!("{text}: {e}"));
            assert_eq!(key.to_string(), shown);
            assert_eq!(key.to_string().parse::<Key>(), Ok(key));
        }
        assert!("ctrl-ctrl-c".parse::<Key>().unwrap_err().contains("repeats a modifier"));
        assert!("pgdown2".parse::<Key>().unwrap_err().contains("is not a key"));
        assert!("".parse::<Key>().is_err());
    }

    #[test]
    fn terminal_events_match_the_written_keys() {
        let cases = [
            (event(KeyCode::Char('c'), KeyModifiers::CONTROL), "ctrl-c"),
            (event(KeyCode::Char('A'), KeyModifiers::SHIFT), "shift-a"),
            (event(KeyCode::Char('?'), KeyModifiers::SHIFT), "?"),
            (event(KeyCode::Up, KeyModifiers::SHIFT), "shift-up"),
            (event(KeyCode::PageDown, KeyModifiers::NONE), "pgdn"),
            (event(KeyCode::Char(' '), KeyModifiers::NONE), "space"),
        ];
        for (e, text) in cases {
            assert_eq!(Key::from_event(&e), text.parse().ok(), "{text}");
        }
    }
}
