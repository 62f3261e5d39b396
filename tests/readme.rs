//! README.md's hand-run example, line by line, exactly as printed, through `sh` with the built
//! binary first on PATH, in a scratch directory that sees the repository's `data/`. Each line
//! must exit 0 and write what it says.

use std::path::{Path, PathBuf};
use std::process::Command;

fn example_lines(readme: &str) -> Vec<String> {
    let start = readme.find("Example, by hand").expect("README has the hand-run example");
    readme[start..]
        .lines()
        .skip(1)
        .skip_while(|l| l.trim().is_empty())
        .take_while(|l| l.starts_with("    "))
        .map(|l| l.trim().to_owned())
        .collect()
}

#[test]
fn the_readme_example_runs_as_printed() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    let lines = example_lines(&readme);
    assert!(lines.len() >= 6 && lines.iter().all(|l| l.starts_with("probelight ")), "{lines:?}");
    let tmp = tempfile::tempdir().unwrap();
    std::os::unix::fs::symlink(root.join("data"), tmp.path().join("data")).unwrap();
    let bin = Path::new(env!("CARGO_BIN_EXE_probelight")).parent().unwrap().to_owned();
    let path = format!("{}:{}", bin.display(), std::env::var("PATH").unwrap_or_default());
    for line in &lines {
        let out = Command::new("sh")
            .args(["-c", &format!("set -e; {line}")])
            .current_dir(tmp.path())
            .env("PATH", &path)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "`{line}` failed:\n{}\n{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(!String::from_utf8_lossy(&out.stderr).contains("panicked"), "`{line}` panicked");
    }
    for written in [
        "s1/manifest.json",
        "narrow.png",
        "light.png",
        "light.csv",
        "light.probe.png",
        "wide-light.jpg",
        "venice.exr",
        "rti/s1.lp",
        "rti/s1_0001.jpg",
    ] {
        assert!(tmp.path().join(written).exists(), "{written} was not written");
    }
    let jpeg = std::fs::read(tmp.path().join("wide-light.jpg")).unwrap();
    assert_eq!(&jpeg[..2], &[0xFF, 0xD8], "a JPEG");
}
