//! A static file server for the built page (`target/web` by default):
//! HTTP/1.1 GET and HEAD on loopback, one connection at a time, with the
//! MIME types a browser needs (`application/wasm` lets it compile the
//! module while it downloads). Paths that leave the folder are refused.

use std::io::{self, BufRead, BufReader, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::path::{Component, Path, PathBuf};
use std::thread::JoinHandle;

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

/// The file under `root` that a request path names (`/` is index.html),
/// or None when it would leave `root`.
pub fn resolve(root: &Path, request_path: &str) -> Option<PathBuf> {
    let path = request_path.split(['?', '#']).next().unwrap_or("/");
    let mut out = root.to_path_buf();
    for c in Path::new(path.trim_start_matches('/')).components() {
        match c {
            Component::Normal(p) => out.push(p),
            Component::CurDir => {}
            _ => return None,
        }
    }
    if path.ends_with('/') || out == root {
        out.push("index.html");
    }
    Some(out)
}

/// A running server; it stops with the process.
pub struct Server {
    pub addr: SocketAddr,
    _thread: JoinHandle<()>,
}

impl Server {
    /// `http://addr/`.
    pub fn url(&self) -> String {
        format!("http://{}/", self.addr)
    }
}

/// Serves `root` on `addr` (port 0: any free port) from a thread.
pub fn serve(root: &Path, addr: SocketAddr) -> io::Result<Server> {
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
    let root = root.to_path_buf();
    let thread = std::thread::Builder::new()
        .name("unif-web-serve".into())
        .spawn(move || {
            for stream in listener.incoming().flatten() {
                if let Err(e) = handle(&root, stream) {
                    eprintln!("unif-web-serve: {e}");
                }
            }
        })?;
    Ok(Server {
        addr,
        _thread: thread,
    })
}

fn handle(root: &Path, mut stream: TcpStream) -> io::Result<()> {
    let mut reader = BufReader::new(stream.try_clone()?);
    let mut request = String::new();
    reader.read_line(&mut request)?;
    // Headers are read and ignored.
    loop {
        let mut line = String::new();
        if reader.read_line(&mut line)? == 0 || line == "\r\n" || line == "\n" {
            break;
        }
    }
    let mut parts = request.split_whitespace();
    let (method, target) = (parts.next().unwrap_or(""), parts.next().unwrap_or("/"));
    let respond = |stream: &mut TcpStream, code: &str, ctype: &str, body: &[u8], head: bool| {
        write!(
            stream,
            "HTTP/1.1 {code}\r\nContent-Type: {ctype}\r\nContent-Length: {}\r\nCache-Control: no-cache\r\nConnection: close\r\n\r\n",
            body.len()
        )?;
        if !head {
            stream.write_all(body)?;
        }
        stream.flush()
    };
    if method != "GET" && method != "HEAD" {
        return respond(
            &mut stream,
            "405 Method Not Allowed",
            "text/plain",
            b"GET only\n",
            false,
        );
    }
    let head = method == "HEAD";
    match resolve(root, target).map(|p| (std::fs::read(&p), p)) {
        Some((Ok(body), p)) => respond(&mut stream, "200 OK", mime_type(&p), &body, head),
        Some((Err(_), _)) => respond(
            &mut stream,
            "404 Not Found",
            "text/plain",
            b"not found\n",
            head,
        ),
        None => respond(
            &mut stream,
            "403 Forbidden",
            "text/plain",
            b"outside the served folder\n",
            head,
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Read;

    fn get(addr: SocketAddr, path: &str) -> (String, Vec<u8>) {
        let mut s = TcpStream::connect(addr).unwrap();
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
    }
}
