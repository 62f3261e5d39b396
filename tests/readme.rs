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

/// The README's synopsis (`## The command line`): for each subcommand, its lines — the one that
/// starts `probelight SUB` and the continuation lines indented under it.
fn synopsis(readme: &str, sub: &str) -> String {
    let start = readme.find("## The command line").expect("README has the command line");
    let mut current = false;
    let mut text = String::new();
    for line in readme[start..].lines().take_while(|l| !l.starts_with("Example, by hand")) {
        if let Some(rest) = line.strip_prefix("    probelight ") {
            current = rest.split_whitespace().next() == Some(sub);
        } else if !line.starts_with("          ") {
            current = false;
        }
        if current {
            text.push_str(line);
            text.push('\n');
        }
    }
    text
}

/// Every option `--help` lists for every subcommand is on that subcommand's lines of the README's
/// synopsis, so the two cannot drift apart.
#[test]
fn every_option_of_the_help_is_in_the_readme() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    let help = |args: &[&str]| {
        let out = Command::new(env!("CARGO_BIN_EXE_probelight")).args(args).output().unwrap();
        assert!(out.status.success(), "{args:?}");
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let top = help(&["--help"]);
    let subs: Vec<String> = top
        .lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .filter_map(|l| l.split_whitespace().next().map(str::to_owned))
        .filter(|s| s != "help")
        .collect();
    assert!(subs.len() >= 12 && subs.iter().any(|s| s == "relight"), "{subs:?}");
    let mut missing = Vec::new();
    for sub in &subs {
        let lines = synopsis(&readme, sub);
        if lines.is_empty() {
            missing.push(format!("probelight {sub}"));
            continue;
        }
        let text = help(&[sub, "--help"]);
        let options = text.lines().skip_while(|l| !l.starts_with("Options:")).filter_map(|l| {
            let word = l.split_whitespace().find(|w| w.starts_with("--"))?;
            Some(word.trim_end_matches(',').to_owned())
        });
        for option in options.filter(|o| o != "--help" && o != "--version") {
            let named = lines
                .match_indices(option.as_str())
                .any(|(i, _)| !lines[i + option.len()..].starts_with(|c: char| c.is_ascii_alphanumeric() || c == '-'));
            if !named {
                missing.push(format!("{sub} {option}"));
            }
        }
    }
    assert!(missing.is_empty(), "in --help but not in the README's command line: {missing:?}");
}

/// The README stays a user's page (at most 150 lines), every file it names exists in the
/// repository, and no document or source file leans on notes a clone does not have.
#[test]
fn the_docs_stand_alone() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    assert!(readme.lines().count() <= 150, "README.md has {} lines", readme.lines().count());
    // Paths in links and in backticks that look like the repository's own files.
    let mut named: Vec<&str> = readme.split("](").skip(1).filter_map(|s| s.split(')').next()).collect();
    named.extend(readme.split('`').skip(1).step_by(2));
    let own = |p: &&str| {
        ["docs/", "board/", "data/", "scripts/", "ARCHITECTURE", "LICENSE"].iter().any(|d| p.starts_with(d))
            && !p.contains(' ')
            && !p.contains('*')
    };
    let named: Vec<&str> = named.into_iter().filter(own).collect();
    assert!(named.len() >= 8, "{named:?}");
    for p in named {
        assert!(root.join(p).exists(), "README.md names {p}, which the repository does not have");
    }
    let mut files = vec![root.join("README.md"), root.join("ARCHITECTURE.md"), root.join("board/README.md")];
    let mut dirs = vec![root.join("docs"), root.join("src")];
    while let Some(d) = dirs.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                dirs.push(p);
            } else if p.extension().is_some_and(|x| x == "md" || x == "rs") {
                files.push(p);
            }
        }
    }
    for f in files {
        let text = std::fs::read_to_string(&f).unwrap();
        for outside in ["../shared", "DESIGN.md"] {
            assert!(!text.contains(outside), "{} cites {outside}, which a clone does not have", f.display());
        }
    }
}
