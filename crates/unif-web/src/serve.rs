//! A static file server for the built page (`target/web` by default):
//! HTTP/1.1 GET and HEAD on loopback only, one request per connection, with
//! the MIME types a browser needs (`application/wasm` lets it compile the
//! module while it downloads).
//!
//! It holds up against clients that misbehave: each connection has its own
//! thread, at most [`ServeLimits::max_connections`] at once (more are told
//! `503` and closed); the request head (request line and headers) must
//! arrive within [`ServeLimits::head_timeout`] and each read within
//! [`ServeLimits::idle_timeout`]; a response must be taken at a floor rate
//! ([`ServeLimits::write_timeout`] for each 64 KiB) and whole within
//! [`ServeLimits::response_timeout`]; the request line and the headers have
//! size limits (`414`, `431`); paths are percent-decoded, resolved through
//! symlinks and refused (`403`) when they end outside the served folder.

use std::io::{self, BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::path::{Component, Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Content type by file extension.
pub fn mime_type(path: &Path) -> &'static str {
    match path.extension().and_then(|e| e.to_str()) {
        Some("html") => "text/html; charset=utf-8",
        Some("js") => "text/javascript; charset=utf-8",
        Some("wasm") => "application/wasm",
        Some("css") => "text/css; charset=utf-8",
        Some("json") => "application/json",
        Some("png") => "image/png",
        Some("unif") => "application/octet-stream",
        _ => "application/octet-stream",
    }
}

/// What the server allows a client.
#[derive(Debug, Clone)]
pub struct ServeLimits {
    /// Connections served at once; more are answered `503` and closed.
    pub max_connections: usize,
    /// Longest wait for any one read of the request.
    pub idle_timeout: Duration,
    /// Longest time from accepting a connection to the end of its headers.
    pub head_timeout: Duration,
    /// Longest wait for the client to take each 64 KiB of a response
    /// (`SEND_CHUNK`); a client slower than that is cut off.
    pub write_timeout: Duration,
    /// Longest time from accepting a connection to the last byte of its
    /// response; a client still reading then is cut off, so that clients
    /// just above the write floor cannot hold every thread for a large file.
    pub response_timeout: Duration,
    /// Longest request line (method, target, version), bytes.
    pub max_request_line: usize,
    /// Longest header block (all header lines), bytes.
    pub max_header_bytes: usize,
    /// Most header lines.
    pub max_headers: usize,
}

impl Default for ServeLimits {
    fn default() -> Self {
        Self {
            max_connections: 64,
            idle_timeout: Duration::from_secs(10),
            head_timeout: Duration::from_secs(20),
            write_timeout: Duration::from_secs(30),
            // The page's largest file (the wasm module, ~10 MB) takes well
            // under a second on loopback.
            response_timeout: Duration::from_secs(120),
            max_request_line: 8 << 10,
            max_header_bytes: 32 << 10,
            max_headers: 100,
        }
    }
}

/// Why a request path was refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PathError {
    /// Bad percent-encoding, a NUL, or not UTF-8 (`400`).
    BadEncoding,
    /// `..`, an absolute part, or a symlink that leaves the folder (`403`).
    Outside,
}

/// Decodes `%XX` escapes (UTF-8); `+` stays `+` (this is a path).
pub fn percent_decode(s: &str) -> Result<String, PathError> {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' {
            // Two hex digits exactly (no sign: `%+4` is not byte 4).
            let digit = |k: usize| {
                b.get(i + k)
                    .and_then(|&c| (c as char).to_digit(16))
                    .ok_or(PathError::BadEncoding)
            };
            out.push((digit(1)? * 16 + digit(2)?) as u8);
            i += 3;
        } else {
            out.push(b[i]);
            i += 1;
        }
    }
    if out.contains(&0) {
        return Err(PathError::BadEncoding);
    }
    String::from_utf8(out).map_err(|_| PathError::BadEncoding)
}

/// The file under `root` that a request path names (`/` and folders give
/// their `index.html`), lexically: the query is dropped, the path
/// percent-decoded, and `..` or absolute parts refused. See
/// [`resolve_file`] for the symlink check.
pub fn resolve(root: &Path, request_path: &str) -> Result<PathBuf, PathError> {
    let path = request_path.split(['?', '#']).next().unwrap_or("/");
    let decoded = percent_decode(path)?;
    if decoded.contains('\\') {
        return Err(PathError::Outside);
    }
    let mut out = root.to_path_buf();
    for c in Path::new(decoded.trim_start_matches('/')).components() {
        match c {
            Component::Normal(p) => out.push(p),
            Component::CurDir => {}
            _ => return Err(PathError::Outside),
        }
    }
    if decoded.ends_with('/') || out == root {
        out.push("index.html");
    }
    Ok(out)
}

/// [`resolve`], then every symlink followed: the real file must lie inside
/// the real `root` (`Ok(None)`: no such file).
pub fn resolve_file(root: &Path, request_path: &str) -> Result<Option<PathBuf>, PathError> {
    let lexical = resolve(root, request_path)?;
    let Ok(real_root) = root.canonicalize() else {
        return Ok(None);
    };
    let mut real = match lexical.canonicalize() {
        Ok(p) => p,
        Err(_) => return Ok(None),
    };
    if !real.starts_with(&real_root) {
        return Err(PathError::Outside);
    }
    if real.is_dir() {
        real = real.join("index.html");
        match real.canonicalize() {
            Ok(p) if p.starts_with(&real_root) => real = p,
            Ok(_) => return Err(PathError::Outside),
            Err(_) => return Ok(None),
        }
    }
    Ok(real.is_file().then_some(real))
}

/// A running server; it stops with the process.
pub struct Server {
    /// The address the server listens on.
    pub addr: SocketAddr,
    _thread: JoinHandle<()>,
}

impl Server {
    /// `http://addr/`.
    pub fn url(&self) -> String {
        format!("http://{}/", self.addr)
    }
}

/// Serves `root` on `addr` (a loopback address; port 0: any free port)
/// from a thread, with the default [`ServeLimits`].
pub fn serve(root: &Path, addr: SocketAddr) -> io::Result<Server> {
    serve_with(root, addr, ServeLimits::default())
}

/// Decrements the connection count when a connection's thread ends.
struct Slot(Arc<AtomicUsize>);

impl Drop for Slot {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

/// [`serve`] with explicit limits.
pub fn serve_with(root: &Path, addr: SocketAddr, limits: ServeLimits) -> io::Result<Server> {
    if !addr.ip().is_loopback() {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!("{addr} is not a loopback address; this server only serves 127.0.0.1"),
        ));
    }
    if !root.is_dir() {
        return Err(io::Error::new(
            io::ErrorKind::NotFound,
            format!(
                "{} is not a folder (give the folder the page was built in, scripts/build-web.sh)",
                root.display()
            ),
        ));
    }
    if !root.join("index.html").is_file() {
        return Err(io::Error::new(
            io::ErrorKind::NotFound,
            format!(
                "{} has no index.html: build the page first (scripts/build-web.sh)",
                root.display()
            ),
        ));
    }
    let listener = TcpListener::bind(addr)?;
    let addr = listener.local_addr()?;
    let root = Arc::new(root.to_path_buf());
    let limits = Arc::new(limits);
    let active = Arc::new(AtomicUsize::new(0));
    let thread = std::thread::Builder::new()
        .name("unif-web-serve".into())
        .spawn(move || {
            for stream in listener.incoming() {
                let Ok(stream) = stream else {
                    // E.g. out of file descriptors: back off instead of spinning.
                    std::thread::sleep(Duration::from_millis(50));
                    continue;
                };
                if active.fetch_add(1, Ordering::SeqCst) >= limits.max_connections {
                    let _slot = Slot(active.clone());
                    busy(stream);
                    continue;
                }
                let slot = Slot(active.clone());
                let (root, limits) = (root.clone(), limits.clone());
                let spawned = std::thread::Builder::new()
                    .name("unif-web-conn".into())
                    .stack_size(256 << 10)
                    .spawn(move || {
                        let _slot = slot;
                        if let Err(e) = handle(&root, &limits, stream) {
                            match e.kind() {
                                io::ErrorKind::WouldBlock
                                | io::ErrorKind::TimedOut
                                | io::ErrorKind::BrokenPipe
                                | io::ErrorKind::ConnectionReset => {}
                                _ => eprintln!("unif-web-serve: {e}"),
                            }
                        }
                    });
                if let Err(e) = spawned {
                    eprintln!("unif-web-serve: cannot start a connection thread: {e}");
                }
            }
        })?;
    Ok(Server {
        addr,
        _thread: thread,
    })
}

/// Tells a client over the connection cap to come back later.
fn busy(mut stream: TcpStream) {
    let _ = stream.set_write_timeout(Some(Duration::from_millis(200)));
    let _ = stream.write_all(
        b"HTTP/1.1 503 Service Unavailable\r\nContent-Type: text/plain\r\nContent-Length: 5\r\n\
          Retry-After: 1\r\nConnection: close\r\n\r\nbusy\n",
    );
}

/// Why the request head could not be read.
enum HeadError {
    TooLong,
    Io(io::Error),
}

/// Reads one line (up to `\n`) of at most `limit` bytes, each read bounded
/// by the idle timeout and all of them by `deadline`.
fn read_line_limited(
    reader: &mut BufReader<TcpStream>,
    limit: usize,
    deadline: Instant,
    idle: Duration,
) -> Result<Vec<u8>, HeadError> {
    let mut line = Vec::new();
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Err(HeadError::Io(io::ErrorKind::TimedOut.into()));
        }
        reader
            .get_ref()
            .set_read_timeout(Some(left.min(idle)))
            .map_err(HeadError::Io)?;
        let buf = reader.fill_buf().map_err(HeadError::Io)?;
        if buf.is_empty() {
            return Err(HeadError::Io(io::ErrorKind::UnexpectedEof.into()));
        }
        let (take, done) = match buf.iter().position(|&b| b == b'\n') {
            Some(i) => (i + 1, true),
            None => (buf.len(), false),
        };
        if line.len() + take > limit {
            return Err(HeadError::TooLong);
        }
        line.extend_from_slice(&buf[..take]);
        reader.consume(take);
        if done {
            return Ok(line);
        }
    }
}

fn respond(
    stream: &mut TcpStream,
    code: &str,
    ctype: &str,
    len: u64,
    body: Option<&mut dyn Read>,
) -> io::Result<()> {
    write!(
        stream,
        "HTTP/1.1 {code}\r\nContent-Type: {ctype}\r\nContent-Length: {len}\r\nCache-Control: no-cache\r\nConnection: close\r\n\r\n",
    )?;
    if let Some(body) = body {
        send_body(&mut body.take(len), stream, None)?;
    }
    stream.flush()
}

/// Bytes the client must take within the write timeout, each time.
const SEND_CHUNK: usize = 64 << 10;

/// Copies `body` to `stream` in chunks of [`SEND_CHUNK`], each of which the
/// client must take within the stream's write timeout (each write call
/// bounded by what is left of it), and all of it by `deadline`; a client
/// that does not is cut off (`TimedOut`, or the socket's `WouldBlock`). The socket's own timeout
/// bounds one `write` call only, and a call that times out having sent a
/// few bytes returns them as progress: a client that never reads would hold
/// its connection (and the thread) for ever, a few kilobytes every timeout.
fn send_body(
    body: &mut dyn Read,
    stream: &mut TcpStream,
    deadline: Option<Instant>,
) -> io::Result<()> {
    let timeout = stream.write_timeout()?.unwrap_or(Duration::from_secs(30));
    let mut buf = vec![0u8; SEND_CHUNK];
    loop {
        let n = body.read(&mut buf)?;
        if n == 0 {
            return Ok(());
        }
        let started = Instant::now();
        let mut sent = 0;
        while sent < n {
            // Each write may block only for what is left of the chunk's
            // time and of the response's.
            let left = timeout.saturating_sub(started.elapsed());
            if left.is_zero() {
                return Err(io::Error::new(
                    io::ErrorKind::TimedOut,
                    format!("the client took {sent} of {n} bytes in {timeout:?}"),
                ));
            }
            let left = match deadline {
                Some(d) => {
                    let whole = d.saturating_duration_since(Instant::now());
                    if whole.is_zero() {
                        return Err(io::Error::new(
                            io::ErrorKind::TimedOut,
                            "the client did not take the response within the response timeout",
                        ));
                    }
                    left.min(whole)
                }
                None => left,
            };
            stream.set_write_timeout(Some(left.max(Duration::from_millis(1))))?;
            match stream.write(&buf[sent..n]) {
                Ok(0) => return Err(io::ErrorKind::WriteZero.into()),
                Ok(k) => sent += k,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e),
            }
        }
    }
}

fn text(stream: &mut TcpStream, code: &str, msg: &str, head: bool) -> io::Result<()> {
    let mut body = msg.as_bytes();
    let len = body.len() as u64;
    respond(
        stream,
        code,
        "text/plain; charset=utf-8",
        len,
        (!head).then_some(&mut body as &mut dyn Read),
    )
}

/// Answers a request refused before it was read whole (`414`, `431`), then
/// reads and drops what the client is still sending (at most 1 s and
/// 16 MiB) before closing: a socket closed with unread input is reset, and
/// the reset can destroy the answer before the client has read it.
fn refuse(stream: &mut TcpStream, status: &str, body: &str) -> io::Result<()> {
    let answered = text(stream, status, body, false);
    let _ = stream.shutdown(std::net::Shutdown::Write);
    let _ = stream.set_read_timeout(Some(Duration::from_millis(200)));
    let end = Instant::now() + Duration::from_secs(1);
    let (mut buf, mut drained) = ([0u8; 16384], 0usize);
    while Instant::now() < end && drained < (16 << 20) {
        match stream.read(&mut buf) {
            Ok(0) | Err(_) => break,
            Ok(n) => drained += n,
        }
    }
    answered
}

fn handle(root: &Path, limits: &ServeLimits, mut stream: TcpStream) -> io::Result<()> {
    let start = Instant::now();
    let deadline = start + limits.head_timeout;
    stream.set_write_timeout(Some(limits.write_timeout))?;
    let mut reader = BufReader::with_capacity(4096, stream.try_clone()?);
    let request = match read_line_limited(
        &mut reader,
        limits.max_request_line,
        deadline,
        limits.idle_timeout,
    ) {
        Ok(l) => l,
        Err(HeadError::TooLong) => {
            return refuse(&mut stream, "414 URI Too Long", "request line too long\n");
        }
        Err(HeadError::Io(e)) if e.kind() == io::ErrorKind::UnexpectedEof => return Ok(()),
        Err(HeadError::Io(e)) => {
            // Timed out: say so (best effort) and close.
            let _ = text(&mut stream, "408 Request Timeout", "too slow\n", false);
            return Err(e);
        }
    };
    let (mut header_bytes, mut headers) = (0usize, 0usize);
    loop {
        // The blank line that ends the block is not a header: it may follow
        // a block of exactly the limit.
        let left = limits.max_header_bytes.saturating_sub(header_bytes) + 2;
        match read_line_limited(&mut reader, left, deadline, limits.idle_timeout) {
            Ok(line) if line == b"\r\n" || line == b"\n" => break,
            Ok(line) => {
                header_bytes += line.len();
                headers += 1;
                if header_bytes > limits.max_header_bytes {
                    return refuse(
                        &mut stream,
                        "431 Request Header Fields Too Large",
                        "headers too large\n",
                    );
                }
                if headers > limits.max_headers {
                    return refuse(
                        &mut stream,
                        "431 Request Header Fields Too Large",
                        "too many headers\n",
                    );
                }
            }
            Err(HeadError::TooLong) => {
                return refuse(
                    &mut stream,
                    "431 Request Header Fields Too Large",
                    "headers too large\n",
                );
            }
            Err(HeadError::Io(e)) if e.kind() == io::ErrorKind::UnexpectedEof => return Ok(()),
            Err(HeadError::Io(e)) => {
                let _ = text(&mut stream, "408 Request Timeout", "too slow\n", false);
                return Err(e);
            }
        }
    }
    let Ok(request) = std::str::from_utf8(&request) else {
        return text(&mut stream, "400 Bad Request", "not UTF-8\n", false);
    };
    let mut parts = request.split_whitespace();
    let (method, target, version) = (parts.next(), parts.next(), parts.next());
    let (Some(method), Some(target), Some(version)) = (method, target, version) else {
        return text(&mut stream, "400 Bad Request", "bad request line\n", false);
    };
    if parts.next().is_some() || !version.starts_with("HTTP/1.") || !target.starts_with('/') {
        return text(&mut stream, "400 Bad Request", "bad request line\n", false);
    }
    if method != "GET" && method != "HEAD" {
        return text(
            &mut stream,
            "405 Method Not Allowed",
            "GET and HEAD only\n",
            false,
        );
    }
    let head = method == "HEAD";
    match resolve_file(root, target) {
        Ok(Some(p)) => match std::fs::File::open(&p) {
            Ok(f) => {
                let len = f.metadata()?.len();
                respond(&mut stream, "200 OK", mime_type(&p), len, None)?;
                if !head {
                    let deadline = start + limits.response_timeout;
                    send_body(&mut f.take(len), &mut stream, Some(deadline))?;
                }
                stream.flush()
            }
            Err(_) => text(&mut stream, "404 Not Found", "not found\n", head),
        },
        Ok(None) => text(&mut stream, "404 Not Found", "not found\n", head),
        Err(PathError::BadEncoding) => text(
            &mut stream,
            "400 Bad Request",
            "bad percent-encoding\n",
            head,
        ),
        Err(PathError::Outside) => text(
            &mut stream,
            "403 Forbidden",
            "outside the served folder\n",
            head,
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn get(addr: SocketAddr, path: &str) -> (String, Vec<u8>) {
        let mut s = TcpStream::connect(addr).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        write!(s, "GET {path} HTTP/1.1\r\nHost: x\r\n\r\n").unwrap();
        let mut all = Vec::new();
        s.read_to_end(&mut all).unwrap();
        let split = all.windows(4).position(|w| w == b"\r\n\r\n").unwrap();
        (
            String::from_utf8_lossy(&all[..split]).into_owned(),
            all[split + 4..].to_vec(),
        )
    }

    #[test]
    fn serves_files_with_their_types_and_refuses_escapes() {
        let dir = std::env::temp_dir().join(format!("unif-web-serve-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("index.html"), b"<p>hi</p>").unwrap();
        std::fs::write(dir.join("m.wasm"), [0u8, 97, 115, 109]).unwrap();
        let server = serve(&dir, "127.0.0.1:0".parse().unwrap()).unwrap();
        let (h, body) = get(server.addr, "/");
        assert!(
            h.starts_with("HTTP/1.1 200") && h.contains("text/html"),
            "{h}"
        );
        assert_eq!(body, b"<p>hi</p>");
        let (h, body) = get(server.addr, "/m.wasm?v=1");
        assert!(h.contains("application/wasm"), "{h}");
        assert_eq!(body, [0u8, 97, 115, 109]);
        assert!(get(server.addr, "/nope.js").0.starts_with("HTTP/1.1 404"));
        assert!(
            get(server.addr, "/../etc/passwd")
                .0
                .starts_with("HTTP/1.1 403")
        );
        assert!(serve(&dir.join("missing"), "127.0.0.1:0".parse().unwrap()).is_err());
        assert!(serve(&dir, "0.0.0.0:0".parse().unwrap()).is_err());
    }

    #[test]
    fn percent_decoding() {
        assert_eq!(percent_decode("/a%20b.txt").unwrap(), "/a b.txt");
        assert_eq!(percent_decode("/%C3%A9").unwrap(), "/é");
        assert_eq!(percent_decode("/%zz"), Err(PathError::BadEncoding));
        assert_eq!(percent_decode("/%2"), Err(PathError::BadEncoding));
        assert_eq!(percent_decode("/a%00"), Err(PathError::BadEncoding));
        assert_eq!(percent_decode("/%ff"), Err(PathError::BadEncoding));
        // A sign is not a hex digit (`from_str_radix` alone takes one).
        for bad in ["/%+41.txt", "/%-1", "/% 4"] {
            assert_eq!(percent_decode(bad), Err(PathError::BadEncoding), "{bad}");
        }
        let root = Path::new("/srv/web");
        assert_eq!(resolve(root, "/%2e%2e/etc/passwd"), Err(PathError::Outside));
        assert_eq!(resolve(root, "/a%2f..%2f..%2fx"), Err(PathError::Outside));
        assert_eq!(resolve(root, "/a\\..\\x"), Err(PathError::Outside));
        assert_eq!(resolve(root, "/").unwrap(), root.join("index.html"));
    }
}
