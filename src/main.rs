//! The `probelight` command line: parse, call the library, map errors to exit codes.

mod cli;

use std::process::ExitCode;

fn main() -> ExitCode {
    // A reader that stops early (`probelight eval S | head`) ends a command quietly, as it ends
    // `cat`. The capture box itself (`serve`, `sweep`) keeps SIGPIPE ignored and handles the error.
    let first = std::env::args().nth(1);
    if !matches!(first.as_deref(), Some("serve" | "sweep")) {
        // SAFETY: restoring a signal's default disposition at start-up, before any thread exists.
        unsafe {
            libc::signal(libc::SIGPIPE, libc::SIG_DFL);
        }
    }
    // One malloc arena for every thread: the box runs two or three threads and has little memory,
    // and glibc's default of one arena a thread kept about 30 MB more resident when training 272
    // frames of 2592x1944 (97 MB against 69 MB; `probelight bench --store DIR --raw`).
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: an allocator setting made at start-up, before any thread exists.
    unsafe {
        libc::mallopt(libc::M_ARENA_MAX, 1);
        libc::mallopt(libc::M_MMAP_THRESHOLD, 1 << 20);
    }
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("PROBELIGHT_LOG")
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    match cli::run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // A board file that does not load is a configuration error (sysexits' EX_CONFIG):
            // the service does not restart on it (the unit's RestartPreventExitStatus=78).
            let code = if e.downcast_ref::<probelight::board::BoardError>().is_some() { 78 } else { 1 };
            eprintln!("probelight: {e}");
            let mut source = std::error::Error::source(&*e);
            while let Some(s) = source {
                let text = s.to_string();
                if !e.to_string().contains(&text) {
                    eprintln!("  caused by: {text}");
                }
                source = s.source();
            }
            ExitCode::from(code)
        }
    }
}
