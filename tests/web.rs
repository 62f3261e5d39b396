//! The page against `probelight serve` on the sim board and `probelight view`, over real
//! sockets: live status during a replay sweep, actions behind the token, relights, uploads, and
//! every refusal.

mod webutil;

use std::process::Command;
use std::time::Duration;
use webutil::{get, raw, request, root, Box};

fn probelight(dir: &std::path::Path, args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_probelight")).args(args).current_dir(dir).output().unwrap()
}

#[test]
fn the_box_page_follows_a_sweep_takes_actions_only_with_the_token_and_relights() {
    let tmp = tempfile::tempdir().unwrap();
    let mut b = Box::start(tmp.path(), &[]);
    let addr = b.addr.clone();
    let index = get(&addr, "/");
    assert_eq!(index.status, 200);
    assert!(index.text().contains("<canvas id=\"sphere\""));
    assert_eq!(get(&addr, "/app.js").header("content-type"), Some("text/javascript; charset=utf-8"));
    let s = get(&addr, "/api/status").json();
    assert_eq!(
        (s["mode"].as_str(), s["state"].as_str(), s["actions"].as_bool()),
        (Some("serve"), Some("idle"), Some(true))
    );
    assert!(!get(&addr, "/api/status").text().contains(&b.token), "the token is not on the page");

    // Actions: no token, a wrong one, then the right one.
    assert_eq!(b.post("/api/sweep/start", None).status, 401);
    let wrong = format!("{}x", &b.token[..b.token.len() - 1]);
    assert_eq!(b.post("/api/sweep/start", Some(&wrong)).status, 403);
    assert_eq!(b.post("/api/sweep/start", Some("")).status, 403);
    assert_eq!(
        b.status_until(|s| s["state"] == "idle", Duration::from_secs(5))["taken"],
        0,
        "refused actions did nothing"
    );
    let token = b.token.clone();
    let started = b.post("/api/sweep/start", Some(&token));
    assert_eq!(started.status, 200, "{}", started.text());
    b.wait_for(|l| l.starts_with("evt web ok state="), Duration::from_secs(10));
    // The store was empty: the sweep made a session named by the date and time.
    let name =
        b.status_until(|s| s["session"] != "(new)", Duration::from_secs(10))["session"].as_str().unwrap().to_owned();
    assert!(name.len() == 15 && name.as_bytes()[8] == b'-', "{name}");

    // The count rises while the replay runs; coverage and the last capture follow it.
    let early = b.status_until(|s| s["taken"].as_u64().is_some_and(|t| t >= 2), Duration::from_secs(60));
    let last = get(&addr, "/api/last.jpg");
    assert_eq!((last.status, last.header("content-type")), (200, Some("image/jpeg")));
    assert_eq!(get(&addr, "/api/coverage.png").header("content-type"), Some("image/png"));
    // The session being captured cannot be deleted.
    assert_eq!(b.post(&format!("/api/sessions/{name}/delete"), Some(&token)).status, 409);
    let done = b.status_until(|s| s["state"] == "done", Duration::from_secs(120));
    assert!(done["taken"].as_u64() > early["taken"].as_u64(), "{early} then {done}");
    assert_eq!(done["stored"], 16, "the recording has 16 frames");
    let events: Vec<String> =
        done["events"].as_array().unwrap().iter().map(|e| e[1].as_str().unwrap().to_owned()).collect();
    assert!(events.iter().any(|e| e == "captured 16"), "{events:?}");
    assert!(events.iter().any(|e| e.starts_with("web http://") && e.ends_with("token …")), "{events:?}");

    // Relighting an untrained session says what to do; train over the page, then relight.
    let untrained = get(&addr, &format!("/api/sessions/{name}/relight?light=0,0,1"));
    assert_eq!(untrained.status, 409, "{}", untrained.text());
    assert!(untrained.text().contains("train"), "{}", untrained.text());
    let trained = b.post("/api/train", Some(&token));
    assert_eq!(trained.status, 200, "{}", trained.text());
    assert!(trained.text().contains("trained n=16"), "{}", trained.text());
    let a = get(&addr, &format!("/api/sessions/{name}/relight?light=-0.5,0.5,0.7&spread=5"));
    assert_eq!((a.status, a.header("content-type")), (200, Some("image/jpeg")), "{}", a.text());
    assert!(a.header("x-eta").is_some() && a.header("x-eta-by").is_some());
    let sum_by = a.header("x-sum-by").expect("the sum rule is reported");
    assert!(sum_by.is_ascii() && sum_by.contains("%CE%A3%CE%BB"), "{sum_by}");
    let bb = get(&addr, &format!("/api/sessions/{name}/relight?light=0.5,0.5,0.7&spread=5"));
    assert_ne!(a.body, bb.body, "another light, another image");
    assert!(a.header("x-light-cut").is_none(), "a light in the sweep is not cut");
    // A light from under the table is cut, and the page is told why the object went dark.
    let below = get(&addr, &format!("/api/sessions/{name}/relight?light=0.2,-1,0.3"));
    assert_eq!(below.status, 200, "{}", below.text());
    assert_eq!(below.header("x-light-cut"), Some("1.000"));
    assert!(below.header("x-warning").is_some_and(|w| w.contains("left out")), "{:?}", below.header("x-warning"));
    let dim = get(&addr, &format!("/api/sessions/{name}/relight?light=0.5,0.5,0.7&spread=5&power=0.25&format=exr"));
    let bright = get(&addr, &format!("/api/sessions/{name}/relight?light=0.5,0.5,0.7&spread=5&power=1&format=exr"));
    let mean = |r: &webutil::Reply| {
        let img = probelight::image_io::decode(
            std::path::Path::new("x.exr"),
            &r.body,
            probelight::base::transfer::Transfer::Linear,
            None,
        )
        .unwrap();
        img.data.iter().map(|&x| f64::from(x)).sum::<f64>() / img.data.len() as f64
    };
    assert!(mean(&dim) < 0.6 * mean(&bright), "a quarter of the power is darker: {} vs {}", mean(&dim), mean(&bright));
    let full = get(&addr, &format!("/api/sessions/{name}/relight?envmap=venice-sunset&yaw=45&size=full&format=png"));
    assert_eq!(full.status, 200, "{}", full.text());
    assert!(full.header("content-disposition").unwrap().contains(&format!("{name}-relit.png")));
    let probe = get(&addr, &format!("/api/sessions/{name}/relight?light=0,0,1&what=probe"));
    assert_eq!(probe.header("content-type"), Some("image/png"));

    // A probe photo upload: a frame of the recording relights; junk and a wrong size are refused.
    let frame = std::fs::read(root().join("tests/fixtures/still-life-16/frame_0003.ppm")).unwrap();
    let up = request(&addr, "POST", &format!("/api/sessions/{name}/relight?kind=photo"), &[], &frame);
    assert_eq!(up.status, 200, "{}", up.text());
    let junk =
        request(&addr, "POST", &format!("/api/sessions/{name}/relight?kind=photo"), &[], b"P6\n96 72\n65535\n\x00\x01");
    assert_eq!(junk.status, 422, "{}", junk.text());
    let small = std::fs::read(root().join("tests/bad-inputs/truncated.jpg")).unwrap();
    assert_eq!(request(&addr, "POST", &format!("/api/sessions/{name}/relight?kind=photo"), &[], &small).status, 422);

    // Sessions list and detail, with each capture's fitted light.
    let list = get(&addr, "/api/sessions").json();
    assert_eq!(list[0]["name"], name.as_str());
    let detail = get(&addr, &format!("/api/sessions/{name}")).json();
    assert_eq!(detail["lights"].as_array().map(Vec::len), Some(16));
    assert_eq!(get(&addr, &format!("/api/sessions/{name}/thumb.jpg?i=3")).status, 200);
    assert_eq!(get(&addr, &format!("/api/sessions/{name}/thumb.jpg?i=99")).status, 404);
    let envmaps = get(&addr, "/api/envmaps").json();
    assert!(envmaps.as_array().unwrap().iter().any(|m| m == "royal-esplanade"));

    // Refusals: bounded heads and bodies, no path outside the store.
    assert_eq!(get(&addr, "/api/sessions/..%2f..%2fetc").status, 404);
    assert_eq!(get(&addr, "/api/sessions/nope/relight?light=0,0,1").status, 404);
    assert_eq!(get(&addr, &format!("/api/sessions/{name}/relight?light=0,0,1&spread=500")).status, 400);
    let huge_head = format!("GET / HTTP/1.1\r\nX-Pad: {}\r\n\r\n", "a".repeat(20_000));
    assert_eq!(raw(&addr, huge_head.as_bytes()).status, 431);
    let too_big =
        &format!("POST /api/sessions/{name}/relight?kind=photo HTTP/1.1\r\nContent-Length: 999999999\r\n\r\n");
    assert_eq!(raw(&addr, too_big.as_bytes()).status, 413);
    assert_eq!(raw(&addr, b"POST /api/train HTTP/1.1\r\nContent-Length: 5\r\n\r\nhello").status, 413);
    assert_eq!(raw(&addr, b"BREW /pot HTTP/1.1\r\n\r\n").status, 405);

    // Selecting and deleting over the page, as on the console.
    assert_eq!(b.post("/api/sessions/other/select", Some(&token)).status, 200);
    assert_eq!(b.post(&format!("/api/sessions/{name}/delete"), Some(&token)).status, 200);
    assert_eq!(get(&addr, &format!("/api/sessions/{name}")).status, 404);
    let seen = b.stop();
    assert!(seen.iter().any(|l| l == &format!("evt web ok deleted {name}")), "{seen:#?}");
    assert_eq!(
        std::fs::read_dir(tmp.path()).unwrap().filter(|e| e.as_ref().unwrap().file_name() != "sessions").count(),
        0,
        "nothing written to TMPDIR"
    );
}

#[test]
fn view_serves_one_session_read_only_and_a_dome_exports_for_rti_tools() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let fixture = root().join("tests/fixtures/still-life-16");
    assert!(probelight(dir, &["import", fixture.to_str().unwrap(), "--session", "s"]).status.success());
    assert!(probelight(dir, &["train", "s", "--rank", "8"]).status.success());
    assert!(probelight(dir, &["import", fixture.to_str().unwrap(), "--session", "hidden"]).status.success());

    // The dome: N images and an .lp naming each with its direction.
    let out = probelight(dir, &["export", "s", "--dome", "9", "--out", "dome"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let lp = std::fs::read_to_string(dir.join("dome/dome.lp")).unwrap();
    let lines: Vec<&str> = lp.lines().collect();
    assert_eq!(lines[0], "9");
    assert_eq!(lines.len(), 10);
    for l in &lines[1..] {
        let f: Vec<&str> = l.split(' ').collect();
        assert_eq!(f.len(), 4, "{l}");
        let img = probelight::image_io::load(&dir.join("dome").join(f[0]), probelight::base::transfer::Transfer::Srgb)
            .unwrap();
        assert!(img.width > 0);
        let v: Vec<f64> = f[1..].iter().map(|x| x.parse().unwrap()).collect();
        assert!(((v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt() - 1.0).abs() < 1e-5 && v[2] > 0.25, "{l}");
    }
    let again = probelight(dir, &["export", "s", "--dome", "9", "--out", "dome"]);
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("not empty"), "{}", String::from_utf8_lossy(&again.stderr));

    let mut child = Command::new(env!("CARGO_BIN_EXE_probelight"))
        .args(["view", "s", "--listen", "127.0.0.1:0"])
        .current_dir(dir)
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    std::io::BufRead::read_line(&mut std::io::BufReader::new(child.stdout.take().unwrap()), &mut line).unwrap();
    let addr = line.split("http://").nth(1).unwrap().split('/').next().unwrap().to_owned();
    let s = get(&addr, "/api/status").json();
    assert_eq!((s["mode"].as_str(), s["actions"].as_bool()), (Some("view"), Some(false)));
    let list = get(&addr, "/api/sessions").json();
    assert_eq!(list.as_array().unwrap().len(), 1, "only the session viewed: {list}");
    assert_eq!(get(&addr, "/api/sessions/hidden").status, 404);
    assert_eq!(get(&addr, "/api/sessions/s/relight?light=0.2,0.3,0.9").status, 200);
    for action in ["/api/sweep/start", "/api/train", "/api/sessions/s/delete"] {
        let r = request(&addr, "POST", action, &[("X-Token", "anything-at-all-here")], b"");
        assert_eq!(r.status, 403, "{action}: {}", r.text());
    }
    assert_eq!(get(&addr, "/api/coverage.png").status, 404);
    let _ = child.kill();
    let _ = child.wait();
    assert!(dir.join("s/manifest.json").exists() && dir.join("hidden/manifest.json").exists());
}
