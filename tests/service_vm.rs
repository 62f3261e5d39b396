//! The package as a maker installs it: Debian 12 booted in a virtual machine with systemd as
//! PID 1 (scripts/service-vm makes the machine with mmdebstrap and runs this), the amd64 `.deb`
//! installed with `apt install ./probelight_*.deb`, and the service checked from outside as a
//! user meets it: it starts and reaches READY, feeds its watchdog, answers `help` and sweeps on
//! its console (a serial port of the machine), serves the page through a forwarded port once
//! the LAN drop-in is in, finishes the capture in flight on `systemctl stop`, keeps the session
//! over a reboot, and `apt remove` keeps the sessions while `apt purge` removes the config.
//!
//! The guest is driven through the QEMU guest agent (`guest-exec`); the console and the page
//! only through what a user has: the serial port and HTTP.
//!
//! Needs PROBELIGHT_VM_DIR (the machine: vmlinuz, initrd.img, disk.img) and PROBELIGHT_VM_DEB
//! (the package); `#[ignore]`d otherwise.

use base64::Engine;
use serde_json::{json, Value};
use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// How long the machine may take to boot under emulation (TCG) before the test calls it hung.
const BOOT: Duration = Duration::from_secs(420);
/// How long one guest command may take (apt, a restart that waits for READY).
const COMMAND: Duration = Duration::from_secs(240);

/// A Debian 12 machine in QEMU: its guest agent, its second serial port (the console) and port
/// 8080 forwarded to `port` on 127.0.0.1.
struct Vm {
    qemu: Child,
    agent: Agent,
    work: PathBuf,
    port: u16,
}

/// The QEMU guest agent over its virtio port: JSON commands, one reply a line.
struct Agent {
    reader: BufReader<UnixStream>,
    writer: UnixStream,
    next_id: u64,
}

impl Agent {
    fn connect(path: &Path) -> Agent {
        let t0 = Instant::now();
        let stream = loop {
            match UnixStream::connect(path) {
                Ok(s) => break s,
                Err(e) => {
                    assert!(t0.elapsed() < Duration::from_secs(30), "agent socket {}: {e}", path.display());
                    std::thread::sleep(Duration::from_millis(100));
                }
            }
        };
        let writer = stream.try_clone().unwrap();
        Agent { reader: BufReader::new(stream), writer, next_id: 1 }
    }

    fn send(&mut self, cmd: &Value) {
        let mut line = serde_json::to_vec(cmd).unwrap();
        line.push(b'\n');
        self.writer.write_all(&line).unwrap();
    }

    /// The next reply line within `timeout` (`None` on timeout).
    fn reply(&mut self, timeout: Duration) -> Option<Value> {
        self.reader.get_ref().set_read_timeout(Some(timeout)).unwrap();
        let mut line = String::new();
        match self.reader.read_line(&mut line) {
            Ok(0) | Err(_) => None,
            Ok(_) => serde_json::from_str(line.trim_start_matches('\u{ff}')).ok(),
        }
    }

    /// Waits until the agent answers (after a boot), discarding replies to older commands.
    fn sync(&mut self, limit: Duration) {
        let t0 = Instant::now();
        loop {
            assert!(t0.elapsed() < limit, "the guest agent did not answer within {limit:?}");
            self.next_id += 1;
            let id = self.next_id;
            self.send(&json!({"execute": "guest-sync", "arguments": {"id": id}}));
            let until = Instant::now() + Duration::from_secs(3);
            while Instant::now() < until {
                match self.reply(Duration::from_secs(3)) {
                    Some(r) if r["return"] == id => return,
                    Some(_) => continue,
                    None => break,
                }
            }
        }
    }

    fn call(&mut self, cmd: Value) -> Value {
        self.send(&cmd);
        let r = self.reply(Duration::from_secs(60)).unwrap_or_else(|| panic!("no reply to {cmd}"));
        assert!(r.get("error").is_none(), "{cmd}: {r}");
        r["return"].clone()
    }

    /// Runs `sh -c script` in the guest: its exit status and its output (stdout then stderr).
    fn exec(&mut self, script: &str) -> (i64, String) {
        let args = json!({"path": "/bin/sh", "arg": ["-c", script], "capture-output": true});
        let pid = self.call(json!({"execute": "guest-exec", "arguments": args}))["pid"].clone();
        let t0 = Instant::now();
        loop {
            let s = self.call(json!({"execute": "guest-exec-status", "arguments": {"pid": pid}}));
            if s["exited"] == true {
                let text = |k: &str| {
                    let b64 = s[k].as_str().unwrap_or("");
                    String::from_utf8_lossy(&base64::engine::general_purpose::STANDARD.decode(b64).unwrap_or_default())
                        .into_owned()
                };
                return (s["exitcode"].as_i64().unwrap_or(-1), text("out-data") + &text("err-data"));
            }
            assert!(t0.elapsed() < COMMAND, "`{script}` still runs after {COMMAND:?}");
            std::thread::sleep(Duration::from_millis(200));
        }
    }
}

impl Vm {
    fn boot(machine: &Path, work: &Path, share: &Path) -> Vm {
        let overlay = work.join("disk.qcow2");
        let _ = std::fs::remove_file(&overlay);
        let made = Command::new("qemu-img")
            .args(["create", "-q", "-f", "qcow2", "-F", "raw", "-b"])
            .arg(machine.join("disk.img"))
            .arg(&overlay)
            .status()
            .unwrap();
        assert!(made.success(), "qemu-img create");
        let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
        let sock = |name: &str| work.join(name).display().to_string();
        let qemu = Command::new("qemu-system-x86_64")
            .args(["-machine", "q35", "-accel", "tcg", "-cpu", "max", "-smp", "2", "-m", "1024"])
            .args(["-display", "none", "-monitor", "none", "-nodefaults", "-no-user-config"])
            .arg("-kernel")
            .arg(machine.join("vmlinuz"))
            .arg("-initrd")
            .arg(machine.join("initrd.img"))
            .args(["-append", "root=/dev/vda rw console=ttyS0 systemd.show_status=false"])
            .args(["-drive", &format!("file={},if=virtio,format=qcow2", overlay.display())])
            // ttyS0: the kernel's and systemd's log; ttyS1: probelight's console.
            .args(["-serial", &format!("file:{}", sock("ttyS0.log"))])
            .args(["-chardev", &format!("socket,id=console,path={},server=on,wait=off", sock("console.sock"))])
            .args(["-serial", "chardev:console"])
            .args(["-device", "virtio-serial-pci"])
            .args(["-chardev", &format!("socket,id=qga,path={},server=on,wait=off", sock("qga.sock"))])
            .args(["-device", "virtserialport,chardev=qga,name=org.qemu.guest_agent.0"])
            .args([
                "-netdev",
                &format!("user,id=net,hostfwd=tcp:127.0.0.1:{port}-:8080"),
                "-device",
                "virtio-net-pci,netdev=net",
            ])
            .args([
                "-virtfs",
                &format!("local,path={},mount_tag=share,security_model=none,readonly=on", share.display()),
            ])
            .stdin(Stdio::null())
            .stdout(std::fs::File::create(work.join("qemu.log")).unwrap())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("qemu-system-x86_64");
        let mut agent = Agent::connect(&work.join("qga.sock"));
        let t0 = Instant::now();
        agent.sync(BOOT);
        eprintln!("booted in {:.0} s", t0.elapsed().as_secs_f64());
        Vm { qemu, agent, work: work.to_owned(), port }
    }

    /// `script` in the guest; panics with its output unless it exits 0.
    fn run(&mut self, script: &str) -> String {
        let (code, out) = self.agent.exec(script);
        assert_eq!(code, 0, "`{script}` exited {code}:\n{out}");
        out
    }

    fn boot_id(&mut self) -> String {
        self.run("cat /proc/sys/kernel/random/boot_id").trim().to_owned()
    }

    /// Reboots and waits for the agent of the new boot (the old one may answer for a while as
    /// the machine goes down).
    fn reboot(&mut self) {
        let before = self.boot_id();
        let t0 = Instant::now();
        // systemd's own reboot, started and not waited for (the agent goes down with it).
        let args = json!({"path": "/bin/systemctl", "arg": ["reboot"]});
        self.agent.call(json!({"execute": "guest-exec", "arguments": args}));
        loop {
            assert!(t0.elapsed() < BOOT, "the machine did not come back within {BOOT:?}");
            std::thread::sleep(Duration::from_secs(2));
            self.agent.sync(BOOT);
            if let (0, id) = self.agent.exec("cat /proc/sys/kernel/random/boot_id") {
                if id.trim() != before {
                    break;
                }
            }
        }
        eprintln!("rebooted in {:.0} s", t0.elapsed().as_secs_f64());
    }

    /// Waits until `script` exits 0 (a unit that comes up after boot); panics after `limit`.
    fn wait_until(&mut self, script: &str, limit: Duration) {
        let t0 = Instant::now();
        loop {
            let (code, out) = self.agent.exec(script);
            if code == 0 {
                return;
            }
            assert!(t0.elapsed() < limit, "`{script}` still fails after {limit:?}: {out}");
            std::thread::sleep(Duration::from_secs(1));
        }
    }

    /// GET `path` from the forwarded page: status and body, or `None` when nothing answers.
    fn get(&self, path: &str) -> Option<(u16, String)> {
        let mut s = std::net::TcpStream::connect(("127.0.0.1", self.port)).ok()?;
        s.set_read_timeout(Some(Duration::from_secs(8))).ok()?;
        let req = format!("GET {path} HTTP/1.1\r\nHost: box\r\nConnection: close\r\n\r\n");
        s.write_all(req.as_bytes()).ok()?;
        let mut out = Vec::new();
        s.read_to_end(&mut out).ok()?;
        let text = String::from_utf8_lossy(&out).into_owned();
        let status = text.split(' ').nth(1)?.parse().ok()?;
        Some((status, text.split_once("\r\n\r\n").map_or(String::new(), |(_, b)| b.to_owned())))
    }
}

impl Drop for Vm {
    fn drop(&mut self) {
        let _ = self.qemu.kill();
        let _ = self.qemu.wait();
        eprintln!("the guest's console log: {}", self.work.join("ttyS0.log").display());
    }
}

/// probelight's console on the machine's second serial port.
struct Console {
    reader: BufReader<UnixStream>,
    writer: UnixStream,
    seen: Vec<String>,
}

impl Console {
    fn connect(work: &Path) -> Console {
        let stream = UnixStream::connect(work.join("console.sock")).unwrap();
        let writer = stream.try_clone().unwrap();
        Console { reader: BufReader::new(stream), writer, seen: Vec::new() }
    }

    fn send(&mut self, line: &str) {
        self.writer.write_all(format!("{line}\r\n").as_bytes()).unwrap();
    }

    /// Lines up to and including the first that `want` accepts.
    fn wait_for(&mut self, want: impl Fn(&str) -> bool, limit: Duration) -> Vec<String> {
        let t0 = Instant::now();
        let mut lines = Vec::new();
        loop {
            assert!(t0.elapsed() < limit, "no such console line within {limit:?}; got {lines:?}");
            self.reader.get_ref().set_read_timeout(Some(Duration::from_secs(1))).unwrap();
            let mut raw = Vec::new();
            match self.reader.read_until(b'\n', &mut raw) {
                Ok(0) => panic!("the console closed; got {lines:?}"),
                Ok(_) => {
                    let line = String::from_utf8_lossy(&raw).trim().to_owned();
                    self.seen.push(line.clone());
                    let done = want(&line);
                    lines.push(line);
                    if done {
                        return lines;
                    }
                }
                Err(_) => continue,
            }
        }
    }
}

/// The board a maker without a Pi writes over the package's `board = "auto"`: the replay
/// camera over the recording in /srv/replay, the sim button and light, the console on the
/// second serial port, the page on every address.
const BOARD: &str = r#"name = "vm"
[camera]
backend = "replay-loop:/srv/replay"
width = 96
height = 72
exposure_us = 10000.0
analogue_gain = 1.0
colour_gains = [1.0, 1.0]
[sweep]
mode = "continuous"
interval_ms = 400
captures = 200
[indicator]
backend = "sim"
[button]
backend = "sim"
[console]
device = "/dev/ttyS1"
[storage]
sessions = "/var/lib/probelight/sessions"
[web]
listen = ["0.0.0.0:8080"]
token = "vm-check-token-0123456789"
"#;

fn property(vm: &mut Vm, name: &str) -> String {
    vm.run(&format!("systemctl show probelight -p {name} --value")).trim().to_owned()
}

fn captured(lines: &[String]) -> Option<u32> {
    lines.iter().filter_map(|l| l.strip_prefix("evt captured ")?.trim().parse().ok()).max()
}

#[test]
#[ignore = "needs a Debian 12 machine and the package: scripts/service-vm"]
fn the_package_installs_boots_and_runs_as_a_service() {
    let machine = PathBuf::from(std::env::var_os("PROBELIGHT_VM_DIR").expect("PROBELIGHT_VM_DIR"));
    let deb = PathBuf::from(std::env::var_os("PROBELIGHT_VM_DEB").expect("PROBELIGHT_VM_DEB"));
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let work = root.join("target/service-vm");
    let share = work.join("share");
    let _ = std::fs::remove_dir_all(&work);
    std::fs::create_dir_all(share.join("replay")).unwrap();
    std::fs::copy(&deb, share.join("probelight.deb")).unwrap();
    for e in std::fs::read_dir(root.join("tests/fixtures/still-life-16")).unwrap() {
        let p = e.unwrap().path();
        if p.file_name().unwrap().to_string_lossy().starts_with("frame_") {
            std::fs::copy(&p, share.join("replay").join(p.file_name().unwrap())).unwrap();
        }
    }
    let mut vm = Vm::boot(&machine, &work, &share);
    vm.run("mkdir -p /mnt/share && mount -t 9p -o trans=virtio,version=9p2000.L,ro share /mnt/share");
    vm.run("cp -r /mnt/share/replay /srv/replay");

    // Installed as a maker installs it. The box file says `auto`, and this is no Pi: the unit
    // fails once with a line that says so, and is not restarted (the exit status is EX_CONFIG).
    let out = vm.run("DEBIAN_FRONTEND=noninteractive apt-get install -y /mnt/share/probelight.deb 2>&1");
    assert!(out.contains("not a Raspberry Pi"), "postinst says which board it picked:\n{out}");
    assert_eq!(vm.run("systemctl is-enabled probelight").trim(), "enabled");
    let groups = vm.run("id -nG probelight");
    for g in ["video", "gpio", "dialout"] {
        assert!(groups.split_whitespace().any(|x| x == g), "probelight is not in {g}: {groups}");
    }
    std::thread::sleep(Duration::from_secs(3));
    assert_eq!(property(&mut vm, "ExecMainStatus"), "78");
    assert_eq!(property(&mut vm, "NRestarts"), "0", "a configuration error is not restarted");
    assert!(vm.run("journalctl -u probelight --no-pager").contains("not a Raspberry Pi"));

    eprintln!("installed; the unit refused `auto` off a Pi with status 78");
    // The maker's own board: the service starts and reaches READY (systemctl waits for it).
    vm.run(&format!("cat > /etc/probelight/board.toml <<'EOF'\n{BOARD}EOF"));
    vm.run("systemctl restart probelight");
    assert_eq!(property(&mut vm, "ActiveState"), "active");
    vm.wait_until("systemctl show probelight -p StatusText --value | grep -q state=idle", Duration::from_secs(10));

    // The unit keeps the page to the box and the USB link: from outside nothing answers. The
    // documented drop-in opens it.
    assert_eq!(vm.get("/api/status"), None, "the page answered outside the unit's IPAddressAllow");
    vm.run("mkdir -p /etc/systemd/system/probelight.service.d && cp /usr/share/probelight/systemd/page-on-lan.conf /etc/systemd/system/probelight.service.d/ && systemctl daemon-reload && systemctl restart probelight");
    let (status, body) = vm.get("/api/status").expect("the page answers once the drop-in is in");
    assert_eq!(status, 200, "{body}");
    assert!(body.contains("\"mode\":\"serve\""), "{body}");

    eprintln!("READY, page answers through the drop-in");
    // The console on the serial port: help, then a sweep from the replay camera.
    let mut console = Console::connect(&work);
    console.send("help");
    console.wait_for(|l| l.contains("ok commands:"), Duration::from_secs(30));
    console.send("sweep start");
    let lines = console.wait_for(|l| l == "evt captured 3", Duration::from_secs(120));
    assert!(lines.iter().any(|l| l.starts_with("ok state=capturing")), "{lines:?}");

    // The watchdog is fed while the sweep runs (WatchdogSec=30: a ping every 15 s).
    let before = property(&mut vm, "WatchdogTimestampMonotonic");
    let lines = console.wait_for(|l| l == "evt captured 45", Duration::from_secs(180));
    assert_ne!(property(&mut vm, "WatchdogTimestampMonotonic"), before, "the watchdog was not fed");
    assert_eq!(property(&mut vm, "ActiveState"), "active");

    // `systemctl stop` in the middle of the sweep: the capture in flight is finished, every
    // acknowledged capture is on disk, and the log and the frames agree.
    vm.run("systemctl stop probelight");
    let tail = console.wait_for(|l| l == "evt stopped", Duration::from_secs(30));
    let acked = captured(&lines).max(captured(&tail)).unwrap();
    assert_eq!(property(&mut vm, "Result"), "success");
    let session = vm.run("ls /var/lib/probelight/sessions").trim().to_owned();
    let dir = format!("/var/lib/probelight/sessions/{session}");
    let records: u32 = vm.run(&format!("wc -l < {dir}/captures.log")).trim().parse().unwrap();
    let frames: u32 = vm.run(&format!("ls {dir}/frames | wc -l")).trim().parse().unwrap();
    assert!(records >= acked && frames == records, "acknowledged {acked}, logged {records}, frames {frames}");
    assert!(!vm.run("journalctl -u probelight --no-pager").contains("panicked"));

    // A reboot: the service comes back by itself with the session as it was. (QEMU's socket
    // takes one client at a time: this console lets go first.)
    drop(console);
    eprintln!("stopped cleanly with {acked} captures acknowledged; rebooting");
    vm.reboot();
    vm.wait_until("systemctl is-active probelight", Duration::from_secs(120));
    assert_eq!(vm.run(&format!("wc -l < {dir}/captures.log")).trim(), records.to_string());
    let mut console = Console::connect(&work);
    console.send("sessions");
    let lines = console.wait_for(|l| l.starts_with("ok ") && l.contains(&session), Duration::from_secs(30));
    assert!(lines.last().unwrap().contains(&session), "{lines:?}");

    eprintln!("the session survived the reboot");
    // Removed: the sessions stay, so does the configuration; purged: the configuration goes, the
    // sessions (the user's work) still stay.
    vm.run("DEBIAN_FRONTEND=noninteractive apt-get remove -y probelight");
    vm.run(&format!(
        "test -f {dir}/captures.log && test -f /etc/probelight/board.toml && ! test -e /usr/bin/probelight"
    ));
    vm.run("DEBIAN_FRONTEND=noninteractive apt-get purge -y probelight");
    vm.run(&format!("test -f {dir}/captures.log && ! test -e /etc/probelight"));
    eprintln!("removed and purged: the sessions stay");
}
