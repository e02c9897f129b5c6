//! Key maps: the shipped ones are valid and complete; every kind of mistake is
//! refused with the file, the line and what is wrong.

use std::process::Command;
use tendon::console::action::Action;
use tendon::console::keymap::{DEFAULT_TEXT, Keymap, KeymapError};

const FILE: &str = "keys.toml";

fn refused(text: &str) -> String {
    match Keymap::from_toml(text, FILE) {
        Ok(_) => panic!("accepted: {text}"),
        Err(KeymapError::Invalid { problems }) => problems.join("\n"),
        Err(other) => panic!("{other}"),
    }
}

#[test]
fn the_shipped_keymaps_are_valid_and_bind_every_action() {
    for file in ["default.toml", "vi.toml"] {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("keymaps").join(file);
        let keymap = Keymap::load(&path).unwrap_or_else(|e| panic!("{file}: {e}"));
        for action in Action::ALL {
            assert!(!keymap.keys_for(action).is_empty(), "{file} leaves {} unbound", action.name());
        }
    }
    assert_eq!(Keymap::builtin().expect("valid").name, "default");
    assert_eq!(Keymap::from_toml(DEFAULT_TEXT, FILE).expect("valid").len(), Keymap::builtin().expect("valid").len());
}

#[test]
fn an_unknown_action_names_its_line() {
    let text = "name = \"x\"\n[bindings]\n\"space\" = \"stop\"\n\"q\" = \"qiut\"\n";
    let message = refused(text);
    assert!(message.starts_with(&format!("{FILE}:4:")), "{message}");
    assert!(message.contains("unknown action \"qiut\"") && message.contains("quit"), "{message}");
}

#[test]
fn an_unknown_key_names_its_line() {
    let message = refused("[bindings]\n\"space\" = \"stop\"\n\"pagedwn\" = \"jog_z_minus\"\n");
    assert!(message.starts_with(&format!("{FILE}:3:")) && message.contains("\"pagedwn\" is not a key"), "{message}");
}

#[test]
fn one_key_bound_twice_is_refused_even_when_written_two_ways() {
    let message = refused("[bindings]\n\"space\" = \"stop\"\n\"shift-a\" = \"arm\"\n\"A\" = \"home\"\n");
    assert!(message.contains(&format!("{FILE}:4:")), "{message}");
    assert!(message.contains("\"A\" is the same key as \"shift-a\", already bound to `arm`"), "{message}");
}

#[test]
fn stop_cannot_be_unbound() {
    let message = refused("[bindings]\n\"q\" = \"quit\"\n");
    assert!(message.contains("no key is bound to `stop`"), "{message}");
}

#[test]
fn syntax_errors_and_unknown_fields_name_their_line() {
    assert!(refused("[bindings]\n\"space\" = stop\n").starts_with(&format!("{FILE}:2:")));
    let message = refused("nmae = \"x\"\n[bindings]\n\"space\" = \"stop\"\n");
    assert!(message.starts_with(&format!("{FILE}:1:")) && message.contains("unknown field `nmae`"), "{message}");
}

#[test]
fn tendon_check_validates_keymaps_too() {
    let dir = std::env::temp_dir().join(format!("tendon-keymap-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[bindings]\n\"space\" = \"stop\"\n\"x\" = \"fly\"\n").expect("write");
    let good = concat!(env!("CARGO_MANIFEST_DIR"), "/keymaps/vi.toml");
    let o = Command::new(env!("CARGO_BIN_EXE_tendon")).args(["check", good]).output().expect("runs");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("ok: key map \"vi\""));
    let o =
        Command::new(env!("CARGO_BIN_EXE_tendon")).args(["check", &bad.display().to_string()]).output().expect("runs");
    assert_eq!(o.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("bad.toml:3:7: unknown action \"fly\""),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}
