//! The little HTTP/1.1 the sketch page needs, on `std::net`: one request per connection
//! (`Connection: close`), a bounded head and body, and a deadline for the whole request so a
//! client that stalls cannot hold its connection (the page's other requests are served on
//! other threads meanwhile).
//!
//! A hand-written reader rather than `tiny_http` because that crate gives no access to its
//! sockets, so neither a read timeout nor a deadline could be set on them.

use std::io::{Read, Write};
use std::time::{Duration, Instant};

/// Largest request head (request line and headers) accepted.
pub const MAX_HEAD: usize = 16 << 10;

/// A parsed request.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Request {
    /// `GET`, `POST`, ….
    pub method: String,
    /// The path, without the query.
    pub path: String,
    /// The query (after `?`), empty without one.
    pub query: String,
    /// Header names lower-cased, in request order.
    pub headers: Vec<(String, String)>,
    /// The body (`Content-Length` bytes).
    pub body: Vec<u8>,
}

impl Request {
    /// The value of header `name` (lower case); `Err` when it is sent more than once.
    pub fn header(&self, name: &str) -> Result<Option<&str>, HttpError> {
        let mut found = self.headers.iter().filter(|(n, _)| n == name).map(|(_, v)| v.as_str());
        let first = found.next();
        if found.next().is_some() {
            return Err(HttpError::new(400, format!("the header {name} is sent more than once")));
        }
        Ok(first)
    }
}

/// A request that cannot be served, with the status to answer it with (0: the client went
/// away before sending a request; nothing is answered).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HttpError {
    /// The status to answer with.
    pub status: u16,
    /// What is wrong, for the client and the server's log.
    pub message: String,
}

impl HttpError {
    /// An error answered with `status`.
    pub fn new(status: u16, message: impl Into<String>) -> Self {
        HttpError { status, message: message.into() }
    }
}

impl std::fmt::Display for HttpError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "HTTP {}: {}", self.status, self.message)
    }
}

/// A byte source with a deadline: `set_timeout` is called with the time left before every
/// read (a `TcpStream`'s read timeout), so the whole request, not each read, is bounded.
pub trait Timed: Read {
    /// Bounds the next read to `left`.
    fn set_timeout(&mut self, left: Duration) -> std::io::Result<()>;
}

impl Timed for std::net::TcpStream {
    fn set_timeout(&mut self, left: Duration) -> std::io::Result<()> {
        self.set_read_timeout(Some(left.max(Duration::from_millis(1))))
    }
}

/// Reads into `buf` before `deadline`; `Ok(0)` at the end of the stream.
fn read_some<S: Timed>(stream: &mut S, buf: &mut [u8], deadline: Instant) -> Result<usize, HttpError> {
    let timed_out = || HttpError::new(408, "the request was not received in time");
    loop {
        let left = deadline.checked_duration_since(Instant::now()).ok_or_else(timed_out)?;
        stream.set_timeout(left).map_err(|e| HttpError::new(500, format!("setting a socket timeout: {e}")))?;
        match stream.read(buf) {
            Ok(n) => return Ok(n),
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {
                return Err(timed_out())
            }
            Err(e) => return Err(HttpError::new(0, format!("reading the request: {e}"))),
        }
    }
}

/// Reads one request from `stream` within `timeout`, its body at most `max_body` bytes
/// (announced by `Content-Length`; chunked bodies are refused).
pub fn read_request<S: Timed>(stream: &mut S, max_body: usize, timeout: Duration) -> Result<Request, HttpError> {
    let deadline = Instant::now() + timeout;
    let mut data = Vec::with_capacity(1024);
    let mut chunk = [0u8; 4096];
    let head_end = loop {
        if let Some(end) = find_head_end(&data) {
            break end;
        }
        if data.len() > MAX_HEAD {
            return Err(HttpError::new(431, format!("the request head is larger than {} KiB", MAX_HEAD >> 10)));
        }
        let n = read_some(stream, &mut chunk, deadline)?;
        if n == 0 {
            let status = if data.is_empty() { 0 } else { 400 };
            return Err(HttpError::new(status, "the connection closed inside the request head"));
        }
        data.extend_from_slice(&chunk[..n]);
    };
    let (head, rest) = data.split_at(head_end);
    let mut request = parse_head(head)?;
    let length = match (request.header("content-length")?, request.header("transfer-encoding")?) {
        (_, Some(_)) => return Err(HttpError::new(411, "chunked bodies are not accepted; send a Content-Length")),
        (None, None) => 0,
        (Some(text), None) => {
            let text = text.trim();
            if text.is_empty() || text.len() > 12 || !text.bytes().all(|b| b.is_ascii_digit()) {
                return Err(HttpError::new(400, format!("Content-Length {text:?} is not a number of bytes")));
            }
            text.parse::<usize>().map_err(|_| HttpError::new(400, "Content-Length out of range"))?
        }
    };
    if length > max_body {
        return Err(HttpError::new(
            413,
            format!("the body is {length} bytes, more than the {} MiB accepted; send it in parts", max_body >> 20),
        ));
    }
    let mut body = Vec::with_capacity(length.min(1 << 20));
    body.extend_from_slice(&rest[..rest.len().min(length)]);
    while body.len() < length {
        let want = (length - body.len()).min(chunk.len());
        let n = read_some(stream, &mut chunk[..want], deadline)?;
        if n == 0 {
            return Err(HttpError::new(400, format!("the body ended after {} of {length} bytes", body.len())));
        }
        body.extend_from_slice(&chunk[..n]);
    }
    request.body = body;
    Ok(request)
}

/// The length of the head including its blank line, once `data` holds it.
fn find_head_end(data: &[u8]) -> Option<usize> {
    let crlf = data.windows(4).position(|w| w == b"\r\n\r\n").map(|i| i + 4);
    let lf = data.windows(2).position(|w| w == b"\n\n").map(|i| i + 2);
    match (crlf, lf) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    }
}

fn parse_head(head: &[u8]) -> Result<Request, HttpError> {
    let bad = |what: String| HttpError::new(400, what);
    let text = std::str::from_utf8(head).map_err(|_| bad("the request head is not UTF-8".into()))?;
    let mut lines = text.split('\n').map(|l| l.strip_suffix('\r').unwrap_or(l));
    let line = lines.next().unwrap_or_default();
    let mut parts = line.split(' ');
    let (method, target, version) = match (parts.next(), parts.next(), parts.next(), parts.next()) {
        (Some(m), Some(t), Some(v), None) if !m.is_empty() && !t.is_empty() => (m, t, v),
        _ => return Err(bad(format!("not an HTTP request line: {:?}", truncate(line)))),
    };
    if version != "HTTP/1.1" && version != "HTTP/1.0" {
        return Err(HttpError::new(505, format!("HTTP version {:?} is not served", truncate(version))));
    }
    if !method.bytes().all(|b| b.is_ascii_uppercase()) {
        return Err(bad(format!("not a method: {:?}", truncate(method))));
    }
    if !target.starts_with('/') {
        return Err(bad(format!("the request target {:?} is not a path", truncate(target))));
    }
    let (path, query) = target.split_once('?').unwrap_or((target, ""));
    let mut headers = Vec::new();
    for line in lines.take_while(|l| !l.is_empty()) {
        let (name, value) =
            line.split_once(':').ok_or_else(|| bad(format!("not a header line: {:?}", truncate(line))))?;
        if name.is_empty() || !name.bytes().all(|b| b.is_ascii_alphanumeric() || b"!#$%&'*+-.^_`|~".contains(&b)) {
            return Err(bad(format!("not a header name: {:?}", truncate(name))));
        }
        headers.push((name.to_ascii_lowercase(), value.trim().to_owned()));
    }
    Ok(Request { method: method.into(), path: path.into(), query: query.into(), headers, body: Vec::new() })
}

fn truncate(s: &str) -> String {
    s.chars().take(80).collect()
}

/// The reason phrase of the statuses the sketch server answers with.
fn reason(status: u16) -> &'static str {
    match status {
        200 => "OK",
        400 => "Bad Request",
        403 => "Forbidden",
        404 => "Not Found",
        405 => "Method Not Allowed",
        408 => "Request Timeout",
        411 => "Length Required",
        413 => "Content Too Large",
        415 => "Unsupported Media Type",
        431 => "Request Header Fields Too Large",
        500 => "Internal Server Error",
        503 => "Service Unavailable",
        505 => "HTTP Version Not Supported",
        _ => "Error",
    }
}

/// Writes a whole response and closes the exchange (`Connection: close`). The page is never
/// framed, sniffed, cached or sent a referrer (its address holds the token).
pub fn write_response(out: &mut impl Write, status: u16, content_type: &str, body: &[u8]) -> std::io::Result<()> {
    let head = format!(
        "HTTP/1.1 {status} {}\r\nContent-Type: {content_type}\r\nContent-Length: {}\r\nCache-Control: no-store\r\n\
         X-Content-Type-Options: nosniff\r\nReferrer-Policy: no-referrer\r\nX-Frame-Options: DENY\r\n\
         Content-Security-Policy: frame-ancestors 'none'\r\nConnection: close\r\n\r\n",
        reason(status),
        body.len()
    );
    out.write_all(head.as_bytes())?;
    out.write_all(body)?;
    out.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Bytes delivered in the given pieces, then the end of the stream (or a stall).
    struct Pieces {
        pieces: std::collections::VecDeque<Vec<u8>>,
        stall_at_end: bool,
    }

    impl Read for Pieces {
        fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
            match self.pieces.pop_front() {
                Some(mut p) => {
                    let n = p.len().min(buf.len());
                    buf[..n].copy_from_slice(&p[..n]);
                    if n < p.len() {
                        self.pieces.push_front(p.split_off(n));
                    }
                    Ok(n)
                }
                None if self.stall_at_end => Err(std::io::ErrorKind::WouldBlock.into()),
                None => Ok(0),
            }
        }
    }

    impl Timed for Pieces {
        fn set_timeout(&mut self, _: Duration) -> std::io::Result<()> {
            Ok(())
        }
    }

    fn read(pieces: &[&[u8]], stall: bool) -> Result<Request, HttpError> {
        let mut s = Pieces { pieces: pieces.iter().map(|p| p.to_vec()).collect(), stall_at_end: stall };
        read_request(&mut s, 100, Duration::from_secs(5))
    }

    #[test]
    fn requests_split_anywhere_parse_the_same() {
        let whole: &[u8] = b"POST /api/labels?x=1 HTTP/1.1\r\nHost: 127.0.0.1:80\r\nContent-Length: 5\r\n\r\nhello";
        let expected = read(&[whole], false).expect("whole");
        assert_eq!(expected.method, "POST");
        assert_eq!(expected.path, "/api/labels");
        assert_eq!(expected.query, "x=1");
        assert_eq!(expected.header("host"), Ok(Some("127.0.0.1:80")));
        assert_eq!(expected.body, b"hello");
        for cut in 1..whole.len() {
            assert_eq!(read(&[&whole[..cut], &whole[cut..]], false).as_ref(), Ok(&expected), "cut at {cut}");
        }
    }

    #[test]
    fn bad_requests_get_their_status() {
        let status = |pieces: &[&[u8]], stall| read(pieces, stall).expect_err("refused").status;
        assert_eq!(status(&[b""], false), 0, "closed before a request: nothing to answer");
        assert_eq!(status(&[b"GET / HTTP/1.1\r\nHost: a"], false), 400);
        assert_eq!(status(&[b"GET / HTTP/1.1\r\nHost: a"], true), 408, "a stalled head times out");
        assert_eq!(status(&[b"POST / HTTP/1.1\r\nContent-Length: 9\r\n\r\nabc"], true), 408);
        assert_eq!(status(&[b"POST / HTTP/1.1\r\nContent-Length: 9\r\n\r\nabc"], false), 400);
        assert_eq!(status(&[b"POST / HTTP/1.1\r\nContent-Length: 101\r\n\r\n"], false), 413);
        assert_eq!(status(&[b"POST / HTTP/1.1\r\nContent-Length: -1\r\n\r\n"], false), 400);
        assert_eq!(status(&[b"POST / HTTP/1.1\r\nContent-Length: 99999999999999999999\r\n\r\n"], false), 400);
        assert_eq!(status(&[b"POST / HTTP/1.1\r\nTransfer-Encoding: chunked\r\n\r\n"], false), 411);
        assert_eq!(status(&[b"GET / HTTP/2\r\n\r\n"], false), 505);
        assert_eq!(status(&[b"GET http://a/ HTTP/1.1\r\n\r\n"], false), 400);
        assert_eq!(status(&[b"GET / HTTP/1.1\r\nno colon\r\n\r\n"], false), 400);
        assert_eq!(status(&[b"GET / HTTP/1.1\r\nBad Name: x\r\n\r\n"], false), 400);
        assert_eq!(status(&[b"GET / HTTP/1.1\r\n\xff: x\r\n\r\n"], false), 400);
        let big = vec![b'a'; MAX_HEAD + 10];
        assert_eq!(status(&[b"GET / HTTP/1.1\r\nX: ", &big], false), 431);
        let twice = read(&[b"GET / HTTP/1.1\r\nHost: a\r\nHost: b\r\n\r\n"], false).expect("parses");
        assert_eq!(twice.header("host").expect_err("twice").status, 400);
    }

    #[test]
    fn responses_close_and_say_their_length() {
        let mut out = Vec::new();
        write_response(&mut out, 403, "application/json", b"{}").expect("write");
        let text = String::from_utf8(out).expect("utf8");
        assert!(text.starts_with("HTTP/1.1 403 Forbidden\r\n"), "{text}");
        assert!(text.contains("Content-Length: 2\r\n") && text.contains("Connection: close\r\n"), "{text}");
        assert!(text.ends_with("\r\n\r\n{}"), "{text}");
    }
}
