//! HTTP/1.1 requests and responses, as much as the box's pages need and with every size bounded:
//! a request head of at most [`MAX_HEAD`] bytes, a body only with `Content-Length` and at most
//! the route's limit, one request per connection (`Connection: close`). The head parser is fed
//! bytes as they arrive and gives the same answer however they are split (tested at every split),
//! like the console's line editor.

use std::io::{Read, Write};

/// Largest request head (request line and headers) taken.
pub const MAX_HEAD: usize = 8 * 1024;
/// Most headers taken.
pub const MAX_HEADERS: usize = 48;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    Get,
    Head,
    Post,
}

/// A parsed request head.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Head {
    pub method: Method,
    /// The path, percent-decoded, without the query.
    pub path: String,
    /// The query's `name=value` pairs, percent-decoded, in order.
    pub query: Vec<(String, String)>,
    /// Header names lowercased, values trimmed.
    pub headers: Vec<(String, String)>,
}

impl Head {
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers.iter().find(|(n, _)| n == name).map(|(_, v)| v.as_str())
    }

    pub fn param(&self, name: &str) -> Option<&str> {
        self.query.iter().find(|(n, _)| n == name).map(|(_, v)| v.as_str())
    }
}

/// A whole request.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Request {
    pub head: Head,
    pub body: Vec<u8>,
}

/// Why a request was refused before it reached a route: its status and a line saying why.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{status} {why}")]
pub struct Refusal {
    pub status: u16,
    pub why: String,
}

pub fn refuse(status: u16, why: impl Into<String>) -> Refusal {
    Refusal { status, why: why.into() }
}

/// Decodes `%XX` escapes (and `+` as a space when `plus` is set); the result must be UTF-8.
pub fn percent_decode(s: &str, plus: bool) -> Result<String, Refusal> {
    let bytes = s.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        match bytes[i] {
            b'%' => {
                let hex = bytes.get(i + 1..i + 3).and_then(|h| std::str::from_utf8(h).ok());
                let v =
                    hex.and_then(|h| u8::from_str_radix(h, 16).ok()).ok_or_else(|| refuse(400, "a bad % escape"))?;
                out.push(v);
                i += 3;
            }
            b'+' if plus => {
                out.push(b' ');
                i += 1;
            }
            b => {
                out.push(b);
                i += 1;
            }
        }
    }
    String::from_utf8(out).map_err(|_| refuse(400, "the request is not UTF-8"))
}

/// Parses a complete head (the bytes before the blank line, without it).
fn parse_head(text: &[u8]) -> Result<Head, Refusal> {
    let text = std::str::from_utf8(text).map_err(|_| refuse(400, "the request head is not text"))?;
    let mut lines = text.split("\r\n");
    let request_line = lines.next().unwrap_or_default();
    let mut parts = request_line.split(' ');
    let (method, target, version) = match (parts.next(), parts.next(), parts.next(), parts.next()) {
        (Some(m), Some(t), Some(v), None) => (m, t, v),
        _ => return Err(refuse(400, "a bad request line")),
    };
    if version != "HTTP/1.1" && version != "HTTP/1.0" {
        return Err(refuse(505, "HTTP/1.0 or HTTP/1.1 only"));
    }
    let method = match method {
        "GET" => Method::Get,
        "HEAD" => Method::Head,
        "POST" => Method::Post,
        _ => return Err(refuse(405, "GET, HEAD and POST only")),
    };
    if !target.starts_with('/') {
        return Err(refuse(400, "the target must be a path"));
    }
    let (raw_path, raw_query) = target.split_once('?').unwrap_or((target, ""));
    let path = percent_decode(raw_path, false)?;
    let mut query = Vec::new();
    for pair in raw_query.split('&').filter(|p| !p.is_empty()) {
        let (n, v) = pair.split_once('=').unwrap_or((pair, ""));
        query.push((percent_decode(n, true)?, percent_decode(v, true)?));
    }
    let mut headers = Vec::new();
    for line in lines {
        if headers.len() == MAX_HEADERS {
            return Err(refuse(431, format!("more than {MAX_HEADERS} headers")));
        }
        let (name, value) = line.split_once(':').ok_or_else(|| refuse(400, "a header without a colon"))?;
        if name.is_empty() || name.bytes().any(|b| b.is_ascii_whitespace() || b.is_ascii_control()) {
            return Err(refuse(400, "a bad header name"));
        }
        headers.push((name.to_ascii_lowercase(), value.trim().to_owned()));
    }
    Ok(Head { method, path, query, headers })
}

/// Collects a request head from bytes as they arrive.
#[derive(Debug, Default)]
pub struct HeadReader {
    buf: Vec<u8>,
}

impl HeadReader {
    /// Feeds bytes; once the head is complete, returns it and the bytes after it (the start of
    /// the body).
    pub fn feed(&mut self, bytes: &[u8]) -> Result<Option<(Head, Vec<u8>)>, Refusal> {
        // Search only where the new bytes can complete the blank line.
        let from = self.buf.len().saturating_sub(3);
        self.buf.extend_from_slice(bytes);
        let end = self.buf[from..].windows(4).position(|w| w == b"\r\n\r\n").map(|p| from + p);
        match end {
            Some(e) if e <= MAX_HEAD => {
                let head = parse_head(&self.buf[..e])?;
                Ok(Some((head, self.buf[e + 4..].to_vec())))
            }
            Some(_) => Err(refuse(431, format!("the request head is over {MAX_HEAD} bytes"))),
            None if self.buf.len() > MAX_HEAD + 3 => {
                Err(refuse(431, format!("the request head is over {MAX_HEAD} bytes")))
            }
            None => Ok(None),
        }
    }
}

/// The body's length from the head: 0 without one, refused when over `max_body` or chunked.
pub fn body_length(head: &Head, max_body: usize) -> Result<usize, Refusal> {
    if head.header("transfer-encoding").is_some() {
        return Err(refuse(411, "send the body with Content-Length"));
    }
    let Some(v) = head.header("content-length") else { return Ok(0) };
    let n: usize = v.parse().map_err(|_| refuse(400, "a bad Content-Length"))?;
    if n > max_body {
        return Err(refuse(413, format!("the body is over {} bytes", max_body)));
    }
    Ok(n)
}

/// Reads one request: the head, then a body of at most `max_body(head)` bytes.
pub fn read_request(stream: &mut impl Read, max_body: impl Fn(&Head) -> usize) -> Result<Request, Refusal> {
    let mut reader = HeadReader::default();
    let mut buf = [0u8; 2048];
    let timed_out = |e: std::io::Error| match e.kind() {
        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut => refuse(408, "the request came too slowly"),
        _ => refuse(400, format!("reading the request: {e}")),
    };
    let (head, mut body) = loop {
        let n = stream.read(&mut buf).map_err(timed_out)?;
        if n == 0 {
            return Err(refuse(400, "the connection closed inside the request head"));
        }
        if let Some(done) = reader.feed(&buf[..n])? {
            break done;
        }
    };
    let len = body_length(&head, max_body(&head))?;
    if body.len() > len {
        body.truncate(len);
    }
    while body.len() < len {
        let want = (len - body.len()).min(buf.len());
        let n = stream.read(&mut buf[..want]).map_err(timed_out)?;
        if n == 0 {
            return Err(refuse(400, "the connection closed inside the body"));
        }
        body.extend_from_slice(&buf[..n]);
    }
    Ok(Request { head, body })
}

/// A header value as sent: `%` and every byte of a non-ASCII character percent-encoded, so the
/// value is ASCII (a browser reads header bytes as Latin-1, and "η" would arrive as "Î·") and
/// `decodeURIComponent` gives the text back.
pub fn header_value(v: &str) -> String {
    let mut out = String::with_capacity(v.len());
    for ch in v.chars() {
        if ch.is_ascii() && ch != '%' {
            out.push(ch);
        } else {
            let mut buf = [0u8; 4];
            for b in ch.encode_utf8(&mut buf).bytes() {
                out.push_str(&format!("%{b:02X}"));
            }
        }
    }
    out
}

/// A response: status, type, extra headers, body.
#[derive(Debug, Clone, PartialEq)]
pub struct Response {
    pub status: u16,
    pub content_type: &'static str,
    pub headers: Vec<(&'static str, String)>,
    pub body: Vec<u8>,
}

fn reason(status: u16) -> &'static str {
    match status {
        200 => "OK",
        204 => "No Content",
        304 => "Not Modified",
        400 => "Bad Request",
        401 => "Unauthorized",
        403 => "Forbidden",
        404 => "Not Found",
        405 => "Method Not Allowed",
        408 => "Request Timeout",
        409 => "Conflict",
        411 => "Length Required",
        413 => "Content Too Large",
        415 => "Unsupported Media Type",
        422 => "Unprocessable Content",
        431 => "Request Header Fields Too Large",
        500 => "Internal Server Error",
        503 => "Service Unavailable",
        505 => "HTTP Version Not Supported",
        _ => "",
    }
}

impl Response {
    pub fn new(status: u16, content_type: &'static str, body: Vec<u8>) -> Self {
        Response { status, content_type, headers: Vec::new(), body }
    }

    pub fn text(status: u16, body: impl Into<String>) -> Self {
        Self::new(status, "text/plain; charset=utf-8", body.into().into_bytes())
    }

    pub fn json(value: &impl serde::Serialize) -> Self {
        match serde_json::to_vec(value) {
            Ok(body) => Self::new(200, "application/json", body),
            Err(e) => Self::text(500, format!("encoding the answer: {e}")),
        }
    }

    pub fn with(mut self, name: &'static str, value: impl Into<String>) -> Self {
        self.headers.push((name, value.into()));
        self
    }

    /// Writes the response; `head_only` leaves the body out (a HEAD request).
    pub fn write_to(&self, w: &mut impl Write, head_only: bool) -> std::io::Result<()> {
        let mut head = format!(
            "HTTP/1.1 {} {}\r\nContent-Type: {}\r\nContent-Length: {}\r\nConnection: close\r\nCache-Control: no-store\r\nX-Content-Type-Options: nosniff\r\n",
            self.status,
            reason(self.status),
            self.content_type,
            self.body.len()
        );
        for (n, v) in &self.headers {
            // Values are ours, but a line break would split the response: drop it.
            head.push_str(&format!("{n}: {}\r\n", header_value(&v.replace(['\r', '\n'], " "))));
        }
        head.push_str("\r\n");
        w.write_all(head.as_bytes())?;
        if !head_only {
            w.write_all(&self.body)?;
        }
        w.flush()
    }
}

impl From<Refusal> for Response {
    fn from(r: Refusal) -> Self {
        Response::text(r.status, r.why)
    }
}

#[cfg(test)]
mod tests;
