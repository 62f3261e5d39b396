use super::*;

fn head(method: &str, target: &str, headers: &[(&str, &str)]) -> Result<Head, Refusal> {
    Head::from_parts(method, target, headers.iter().map(|(n, v)| (*n, v.as_bytes())))
}

#[test]
fn a_head_decodes_its_path_query_and_headers() {
    let h =
        head("GET", "/api/relight/s%201?light=0.1,0.2,0.9&spread=5&name=a+b&flag", &[("X-Token", "  abc ")]).unwrap();
    assert_eq!(h.method, Method::Get);
    assert_eq!(h.path, "/api/relight/s 1");
    assert_eq!(h.param("light"), Some("0.1,0.2,0.9"));
    assert_eq!(h.param("name"), Some("a b"), "+ is a space in the query");
    assert_eq!(h.param("flag"), Some(""));
    assert_eq!(h.header("x-token"), Some("abc"));
    let plus = head("GET", "/a+b", &[]).unwrap();
    assert_eq!(plus.path, "/a+b", "+ stays itself in the path");
    assert_eq!(head("HEAD", "/", &[]).unwrap().method, Method::Head);
    assert_eq!(head("POST", "/", &[]).unwrap().method, Method::Post);
}

#[test]
fn a_bad_head_is_refused_with_its_status() {
    let cases: &[(&str, &str, u16)] = &[
        ("DELETE", "/", 405),
        ("OPTIONS", "/", 405),
        ("BREW", "/pot", 405),
        ("GET", "http://x/", 400),
        ("GET", "*", 400),
        ("GET", "/%zz", 400),
        ("GET", "/%ff", 400),
        ("GET", "/?a=%e2%82", 400),
    ];
    for &(method, target, want) in cases {
        let got = head(method, target, &[]).unwrap_err();
        assert_eq!(got.status, want, "{method} {target}: {got}");
    }
    let names: Vec<String> = (0..=MAX_HEADERS).map(|i| format!("h{i}")).collect();
    let many: Vec<(&str, &str)> = names.iter().map(|n| (n.as_str(), "v")).collect();
    assert_eq!(head("GET", "/", &many).unwrap_err().status, 431);
    assert!(head("GET", "/", &many[..MAX_HEADERS]).is_ok(), "exactly the limit is taken");
    let latin1 = Head::from_parts("GET", "/", [("x", &b"\xff"[..])]).unwrap_err();
    assert_eq!(latin1.status, 400);
}

#[test]
fn no_header_value_can_split_a_response() {
    let r = Response::text(200, "hi").with("X-Eta", "1e-3\r\nSet-Cookie: x").with("X-Eta-By", "leave-one-out η, 50 %");
    let sent = r.sent_headers();
    assert_eq!(sent[0], ("Content-Type", "text/plain; charset=utf-8".to_owned()));
    assert!(sent.contains(&("Cache-Control", "no-store".to_owned())));
    assert!(sent.contains(&("X-Eta", "1e-3  Set-Cookie: x".to_owned())), "{sent:?}");
    assert!(sent.contains(&("X-Eta-By", "leave-one-out %CE%B7, 50 %25".to_owned())), "{sent:?}");
    assert!(sent.iter().all(|(_, v)| v.is_ascii() && !v.contains(['\r', '\n'])));
}
