//! Recorded console sessions (`tests/console-sessions/NAME.in`, bytes as typed or sent) against
//! their recorded transcripts (`NAME.expected`). Each session is fed whole and split at every byte
//! boundary; the replies must not change. The handler answers `ok <parsed command>`, so the
//! transcript pins down parsing, editing and error replies. A mismatch writes `NAME.actual`.

mod common;

use std::path::{Path, PathBuf};

use common::console_replies as run;

fn check(name: &str) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/console-sessions");
    let input = std::fs::read(dir.join(format!("{name}.in"))).unwrap();
    let whole = run(&[&input]);
    for cut in 0..=input.len() {
        let (a, b) = input.split_at(cut);
        assert_eq!(run(&[a, b]), whole, "{name}: split at byte {cut} changes the replies");
    }
    let expected: PathBuf = dir.join(format!("{name}.expected"));
    let want = std::fs::read(&expected).unwrap_or_default();
    if whole != want {
        let actual = dir.join(format!("{name}.actual"));
        std::fs::write(&actual, &whole).unwrap();
        panic!("{name}: replies differ from {}; wrote {}", expected.display(), actual.display());
    }
}

#[test]
fn operator_at_picocom() {
    check("operator-picocom");
}

#[test]
fn script_with_lf_endings() {
    check("script-lf");
}

#[test]
fn hostile_bytes() {
    check("hostile");
}
