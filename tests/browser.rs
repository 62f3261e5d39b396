//! The page in a real browser: Debian's headless Chromium driven over WebDriver (chromedriver)
//! against `probelight serve` on the sim board. The status page counts a replay sweep up, the
//! sessions page shows the trained session, and dragging on the sphere changes the relit image.
//! A screenshot of each page is kept in `target/screenshots/` (and, with
//! `PROBELIGHT_UPDATE_SHOTS=1`, in `docs/pages/`, which docs/page.md shows).
//!
//! Ignored by plain `cargo test` (it needs `chromium` and `chromium-driver`); `scripts/test`
//! runs it (`cargo test --test browser -- --ignored`).

mod webutil;

use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use webutil::{request, root, Box};

const ELEMENT: &str = "element-6066-11e4-a52e-4f735466cecf";

struct Driver {
    child: Child,
    addr: String,
    session: String,
}

impl Driver {
    fn call(&self, method: &str, path: &str, body: Value) -> Value {
        let bytes = if method == "GET" { Vec::new() } else { serde_json::to_vec(&body).unwrap() };
        let r = request(
            &self.addr,
            method,
            &format!("/session/{}{path}", self.session),
            &[("Content-Type", "application/json")],
            &bytes,
        );
        let v = r.json();
        assert_eq!(r.status, 200, "{method} {path}: {v}");
        v["value"].clone()
    }

    fn start() -> Driver {
        let bin = ["/usr/bin/chromedriver", "/usr/lib/chromium/chromedriver"]
            .into_iter()
            .find(|p| Path::new(p).exists())
            .expect("the browser test needs Debian's chromium and chromium-driver: apt-get install chromium chromium-driver (.ci/run does)");
        let port = {
            let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
            l.local_addr().unwrap().port()
        };
        let child = Command::new(bin)
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let addr = format!("127.0.0.1:{port}");
        let until = Instant::now() + Duration::from_secs(30);
        while std::net::TcpStream::connect(&addr).is_err() {
            assert!(Instant::now() < until, "chromedriver did not start");
            std::thread::sleep(Duration::from_millis(100));
        }
        let profile = tempfile::tempdir().unwrap().keep();
        let caps = json!({"capabilities": {"alwaysMatch": {"browserName": "chrome", "goog:chromeOptions": {
            "binary": "/usr/bin/chromium",
            "args": ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                     "--window-size=1280,1100", format!("--user-data-dir={}", profile.display())]
        }}}});
        let r = request(
            &addr,
            "POST",
            "/session",
            &[("Content-Type", "application/json")],
            &serde_json::to_vec(&caps).unwrap(),
        );
        let v = r.json();
        assert_eq!(r.status, 200, "new session: {v}");
        let session = v["value"]["sessionId"].as_str().unwrap().to_owned();
        Driver { child, addr, session }
    }

    fn find(&self, css: &str) -> String {
        self.call("POST", "/element", json!({"using": "css selector", "value": css}))[ELEMENT]
            .as_str()
            .unwrap()
            .to_owned()
    }

    fn text(&self, css: &str) -> String {
        let e = self.find(css);
        self.call("GET", &format!("/element/{e}/text"), json!({})).as_str().unwrap_or_default().to_owned()
    }

    fn click(&self, css: &str) {
        let e = self.find(css);
        self.call("POST", &format!("/element/{e}/click"), json!({}));
    }

    fn type_into(&self, css: &str, text: &str) {
        let e = self.find(css);
        self.call("POST", &format!("/element/{e}/value"), json!({"text": text}));
    }

    fn script(&self, js: &str) -> Value {
        self.call("POST", "/execute/sync", json!({"script": js, "args": []}))
    }

    /// Waits until `css`'s text satisfies `want`; returns it.
    fn wait_text(&self, css: &str, want: impl Fn(&str) -> bool, timeout: Duration) -> String {
        let until = Instant::now() + timeout;
        loop {
            let t = self.text(css);
            if want(&t) {
                return t;
            }
            assert!(Instant::now() < until, "{css} stayed `{t}`");
            std::thread::sleep(Duration::from_millis(150));
        }
    }

    /// Drags on `css` from its centre by the given steps (pixels), `ms` per step.
    fn drag(&self, css: &str, steps: &[(i64, i64)], ms: u64) {
        let e = self.find(css);
        let mut actions = vec![
            json!({"type": "pointerMove", "origin": {ELEMENT: e}, "x": 0, "y": 0}),
            json!({"type": "pointerDown", "button": 0}),
        ];
        for (x, y) in steps {
            actions.push(json!({"type": "pointerMove", "origin": {ELEMENT: e}, "x": x, "y": y, "duration": ms}));
        }
        actions.push(json!({"type": "pointerUp", "button": 0}));
        self.call(
            "POST",
            "/actions",
            json!({"actions": [{"type": "pointer", "id": "mouse",
            "parameters": {"pointerType": "mouse"}, "actions": actions}]}),
        );
    }

    fn screenshot(&self, name: &str) {
        let b64 = self.call("GET", "/screenshot", json!({}));
        let png = decode_base64(b64.as_str().unwrap());
        assert!(png.starts_with(b"\x89PNG"), "a PNG screenshot");
        let dirs: Vec<PathBuf> = std::iter::once(root().join("target/screenshots"))
            .chain(std::env::var_os("PROBELIGHT_UPDATE_SHOTS").map(|_| root().join("docs/pages")))
            .collect();
        for d in dirs {
            std::fs::create_dir_all(&d).unwrap();
            std::fs::write(d.join(format!("{name}.png")), &png).unwrap();
        }
    }
}

impl Drop for Driver {
    fn drop(&mut self) {
        let _ = request(&self.addr, "DELETE", &format!("/session/{}", self.session), &[], b"");
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn decode_base64(s: &str) -> Vec<u8> {
    use base64::Engine;
    base64::engine::general_purpose::STANDARD.decode(s).expect("base64 from the WebDriver")
}

#[test]
#[ignore = "needs chromium and chromium-driver; scripts/test runs it"]
fn a_browser_watches_the_sweep_trains_and_relights_by_dragging_the_light() {
    let tmp = tempfile::tempdir().unwrap();
    let b = Box::start(tmp.path(), &[]);
    let d = Driver::start();
    d.call("POST", "/url", json!({"url": format!("http://{}/", b.addr)}));
    d.wait_text("#mode", |t| t == "on the box", Duration::from_secs(20));

    // Start the sweep from the page with the console's token; the count rises.
    d.type_into("#token", &b.token);
    d.click("#start");
    d.wait_text("#action-reply", |t| t.starts_with("200"), Duration::from_secs(20));
    let first: u32 =
        d.wait_text("#count", |t| t.parse::<u32>().is_ok_and(|n| n >= 2), Duration::from_secs(60)).parse().unwrap();
    let later: u32 = d
        .wait_text("#count", |t| t.parse::<u32>().is_ok_and(|n| n > first + 2), Duration::from_secs(60))
        .parse()
        .unwrap();
    assert!(later > first);
    d.wait_text("#state", |t| t == "done", Duration::from_secs(120));
    d.wait_text("#events", |t| t.contains("captured 16"), Duration::from_secs(10));
    // The map's address changes with every status version, and a new one loads in the
    // background (its width is 0 until it has): wait for a loaded one.
    let until = Instant::now() + Duration::from_secs(10);
    while d.script("return document.getElementById('coverage').naturalWidth").as_u64() == Some(0) {
        assert!(Instant::now() < until, "the coverage map never loaded");
        std::thread::sleep(Duration::from_millis(150));
    }
    d.screenshot("status");

    // Train from the page.
    d.click("#train");
    d.wait_text("#action-reply", |t| t.contains("trained n=16"), Duration::from_secs(300));

    // The sessions page shows it, with its capture lights.
    d.click("button[data-tab=sessions]");
    d.wait_text("#session-list", |t| t.contains("trained"), Duration::from_secs(20));
    d.click(".session");
    d.wait_text("#detail-ball", |t| t.contains("ball"), Duration::from_secs(20));
    d.screenshot("sessions");

    // Relight: a first image, then dragging the light changes it.
    d.click("button[data-tab=relight]");
    d.wait_text("#updates", |t| t.parse::<u32>().is_ok_and(|n| n >= 1), Duration::from_secs(30));
    let pixels = "const c = document.createElement('canvas'); const i = document.getElementById('relit'); \
                  c.width = i.naturalWidth; c.height = i.naturalHeight; const g = c.getContext('2d'); g.drawImage(i, 0, 0); \
                  return Array.from(g.getImageData(0, 0, c.width, c.height).data.filter((_, k) => k % 97 == 0));";
    let before = d.script(pixels);
    let n0: u32 = d.text("#updates").parse().unwrap();
    let steps: Vec<(i64, i64)> = (0..20).map(|k| (60 - 6 * k, -40 + 4 * k)).collect();
    d.drag("#sphere", &steps, 100);
    let n1: u32 = d
        .wait_text("#updates", |t| t.parse::<u32>().is_ok_and(|n| n >= n0 + 3), Duration::from_secs(30))
        .parse()
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));
    let after = d.script(pixels);
    assert_ne!(before, after, "dragging the light changed the relit image");
    let eta = d.text("#eta");
    assert!(eta.contains('e'), "the η used is shown: {eta}");
    eprintln!("page: {} relights while dragging, {} per second in the page", n1 - n0, d.text("#rate"));
    d.screenshot("relight");
    drop(d);
    b.stop();
}
