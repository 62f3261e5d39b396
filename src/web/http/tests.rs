use super::*;

const REQ: &[u8] =
    b"GET /api/relight/s%201?light=0.1,0.2,0.9&spread=5&name=a+b HTTP/1.1\r\nHost: x\r\nX-Token:  abc \r\n\r\nBODY";

#[test]
fn a_head_parses_the_same_at_every_split() {
    let mut whole = HeadReader::default();
    let (head, rest) = whole.feed(REQ).unwrap().unwrap();
    assert_eq!(head.method, Method::Get);
    assert_eq!(head.path, "/api/relight/s 1");
    assert_eq!(head.param("light"), Some("0.1,0.2,0.9"));
    assert_eq!(head.param("name"), Some("a b"));
    assert_eq!(head.header("x-token"), Some("abc"));
    assert_eq!(rest, b"BODY");
    for split in 0..REQ.len() {
        for step in [1, 3, 7] {
            let mut r = HeadReader::default();
            let mut got = r.feed(&REQ[..split]).unwrap();
            let mut i = split;
            while got.is_none() && i < REQ.len() {
                let j = (i + step).min(REQ.len());
                got = r.feed(&REQ[i..j]).unwrap();
                i = j;
            }
            let (h, mut rest) = got.unwrap_or_else(|| panic!("split {split} step {step}: incomplete"));
            rest.extend_from_slice(&REQ[i..]);
            assert_eq!((h, rest), (head.clone(), b"BODY".to_vec()), "split {split} step {step}");
        }
    }
}

#[test]
fn oversized_and_malformed_heads_are_refused_with_their_status() {
    let mut r = HeadReader::default();
    let mut status = None;
    for _ in 0..100 {
        match r.feed(&[b'a'; 200]) {
            Ok(None) => continue,
            Ok(Some(_)) => panic!("no blank line was sent"),
            Err(e) => {
                status = Some(e.status);
                break;
            }
        }
    }
    assert_eq!(status, Some(431), "an endless head stops at MAX_HEAD");
    let cases: &[(&[u8], u16)] = &[
        (b"GET / HTTP/1.1 extra\r\n\r\n", 400),
        (b"DELETE / HTTP/1.1\r\n\r\n", 405),
        (b"GET / HTTP/2\r\n\r\n", 505),
        (b"GET http://x/ HTTP/1.1\r\n\r\n", 400),
        (b"GET /%zz HTTP/1.1\r\n\r\n", 400),
        (b"GET /%ff HTTP/1.1\r\n\r\n", 400),
        (b"GET / HTTP/1.1\r\nno colon\r\n\r\n", 400),
        (b"GET / HTTP/1.1\r\nbad name: x\r\n\r\n", 400),
        (b"GET / HTTP/1.1\r\n\xff: x\r\n\r\n", 400),
    ];
    for (bytes, want) in cases {
        let got = HeadReader::default().feed(bytes).unwrap_err();
        assert_eq!(got.status, *want, "{:?}: {got}", String::from_utf8_lossy(bytes));
    }
    let many: String = (0..=MAX_HEADERS).map(|i| format!("h{i}: v\r\n")).collect();
    let req = format!("GET / HTTP/1.1\r\n{many}\r\n");
    assert_eq!(HeadReader::default().feed(req.as_bytes()).unwrap_err().status, 431);
}

#[test]
fn bodies_need_a_length_within_the_limit() {
    let read = |bytes: &[u8], max: usize| read_request(&mut &bytes[..], |_| max);
    let ok = read(b"POST /x HTTP/1.1\r\nContent-Length: 5\r\n\r\nhello and more", 10).unwrap();
    assert_eq!(ok.body, b"hello");
    assert_eq!(read(b"POST /x HTTP/1.1\r\nContent-Length: 11\r\n\r\nhello", 10).unwrap_err().status, 413);
    assert_eq!(read(b"POST /x HTTP/1.1\r\nContent-Length: 9\r\n\r\nhello", 10).unwrap_err().status, 400);
    assert_eq!(read(b"POST /x HTTP/1.1\r\nContent-Length: -1\r\n\r\n", 10).unwrap_err().status, 400);
    assert_eq!(read(b"POST /x HTTP/1.1\r\nTransfer-Encoding: chunked\r\n\r\n", 10).unwrap_err().status, 411);
    assert_eq!(read(b"GET /x HTTP/1.1\r\n", 10).unwrap_err().status, 400);
}

#[test]
fn a_response_cannot_be_split_by_a_header_value() {
    let mut out = Vec::new();
    Response::text(200, "hi").with("X-Eta", "1e-3\r\nSet-Cookie: x").write_to(&mut out, false).unwrap();
    let text = String::from_utf8(out).unwrap();
    assert!(text.starts_with("HTTP/1.1 200 OK\r\n"));
    assert!(text.contains("X-Eta: 1e-3  Set-Cookie: x\r\n"), "{text}");
    assert!(text.ends_with("\r\n\r\nhi"));
    let mut utf8 = Vec::new();
    Response::text(200, "hi").with("X-Eta-By", "leave-one-out η, 50 %").write_to(&mut utf8, false).unwrap();
    assert!(String::from_utf8(utf8).unwrap().contains("X-Eta-By: leave-one-out %CE%B7, 50 %25\r\n"));
    let mut head_only = Vec::new();
    Response::text(200, "hi").write_to(&mut head_only, true).unwrap();
    assert!(String::from_utf8(head_only).unwrap().ends_with(
        "Content-Length: 2\r\nConnection: close\r\nCache-Control: no-store\r\nX-Content-Type-Options: nosniff\r\n\r\n"
    ));
}
