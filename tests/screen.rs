//! The screens, rendered into `ratatui`'s `TestBackend` from a console driven by
//! the mock pack: what an operator looks for is on them, at 80x24 and 200x60.

mod common;
use common::Rig;
use ratatui::Terminal;
use ratatui::backend::TestBackend;
use tendon::console::action::Action;
use tendon::console::keymap::Keymap;
use tendon::console::view::{Theme, draw};

fn render(rig: &mut Rig, width: u16, height: u16, theme: Theme) -> String {
    rig.console.refresh_measured();
    let keymap = Keymap::builtin().expect("the built-in keymap is valid");
    let mut terminal = Terminal::new(TestBackend::new(width, height)).expect("a test terminal");
    terminal.draw(|f| draw(f, &rig.console, &keymap, &theme)).expect("drawn");
    let buffer = terminal.backend().buffer();
    let mut text = String::new();
    for y in 0..height {
        for x in 0..width {
            text.push_str(buffer[(x, y)].symbol());
        }
        text.push('\n');
    }
    text
}

#[test]
fn look() {
    let mut rig = Rig::armed();
    rig.bend(3);
    rig.run(1.0);
    println!("{}", render(&mut rig, 80, 24, Theme { color: true }));
    rig.console.act(Action::NextPanel);
    println!("{}", render(&mut rig, 80, 24, Theme { color: true }));
    rig.console.act(Action::NextPanel);
    println!("{}", render(&mut rig, 80, 24, Theme { color: true }));
    rig.console.act(Action::NextPanel);
    println!("{}", render(&mut rig, 80, 24, Theme { color: true }));
    println!("{}", render(&mut rig, 200, 60, Theme { color: true }));
    rig.console.act(Action::Help);
    println!("{}", render(&mut rig, 80, 24, Theme { color: true }));
}
