//! A request as the routes see it and the response they give, whatever carries them
//! ([`super::service`] does, over hyper). A request's head is bounded by the server
//! ([`MAX_HEAD`] bytes, [`MAX_HEADERS`] headers); [`Head::from_parts`] decodes its target once
//! (percent escapes, the query's pairs) and takes GET, HEAD and POST only.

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
    /// The head of a request from its method, its target as sent (`/path?query`) and its
    /// headers: the path and the query percent-decoded (`+` is a space in the query), names
    /// lowercased and values trimmed. Another method is 405, a target that is no path 400.
    pub fn from_parts<'a>(
        method: &str,
        target: &str,
        headers: impl IntoIterator<Item = (&'a str, &'a [u8])>,
    ) -> Result<Head, Refusal> {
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
        let mut list = Vec::new();
        for (name, value) in headers {
            if list.len() == MAX_HEADERS {
                return Err(refuse(431, format!("more than {MAX_HEADERS} headers")));
            }
            let value = std::str::from_utf8(value).map_err(|_| refuse(400, "a header value is not text"))?;
            list.push((name.to_ascii_lowercase(), value.trim().to_owned()));
        }
        Ok(Head { method, path, query, headers: list })
    }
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

    /// The headers as sent: the ones every answer carries (its type, no caching, no sniffing),
    /// then the route's own, each value one line of ASCII ([`header_value`], line breaks made
    /// spaces), so no value can split the response.
    pub fn sent_headers(&self) -> Vec<(&'static str, String)> {
        let mut sent = vec![
            ("Content-Type", self.content_type.to_owned()),
            ("Cache-Control", "no-store".to_owned()),
            ("X-Content-Type-Options", "nosniff".to_owned()),
        ];
        sent.extend(self.headers.iter().map(|(n, v)| (*n, header_value(&v.replace(['\r', '\n'], " ")))));
        sent
    }
}

impl From<Refusal> for Response {
    fn from(r: Refusal) -> Self {
        Response::text(r.status, r.why)
    }
}

#[cfg(test)]
mod tests;
