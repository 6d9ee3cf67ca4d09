//! The static server under misbehaving clients, on loopback, bounded in
//! time: idle and half-sent requests do not block others, over-long lines
//! and header floods are refused, many connections at once are served or
//! told 503, symlinks out of the folder are refused, names are
//! percent-decoded, and `--help` prints usage.

// Test, benchmark and example code may unwrap (the workspace lint is for
// library and binary code).
#![allow(clippy::unwrap_used)]
#![cfg(not(target_arch = "wasm32"))]

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use unif_web::serve::{ServeLimits, serve_with};

fn site(name: &str) -> PathBuf {
    let dir = std::env::temp_dir()
        .join(format!("unif-serve-test-{}", std::process::id()))
        .join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("sub")).unwrap();
    std::fs::write(dir.join("index.html"), b"<p>hi</p>").unwrap();
    std::fs::write(dir.join("a b.txt"), b"spaced").unwrap();
    std::fs::write(dir.join("sub/index.html"), b"sub").unwrap();
    dir
}

fn limits() -> ServeLimits {
    ServeLimits {
        max_connections: 16,
        idle_timeout: Duration::from_millis(400),
        head_timeout: Duration::from_millis(1500),
        write_timeout: Duration::from_secs(5),
        response_timeout: Duration::from_secs(60),
        max_request_line: 1024,
        max_header_bytes: 4096,
        max_headers: 20,
    }
}

fn connect(addr: SocketAddr) -> TcpStream {
    let s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    s.set_write_timeout(Some(Duration::from_secs(10))).unwrap();
    s
}

/// Sends `request`, returns the status line and body (the server closes).
fn exchange(addr: SocketAddr, request: &[u8]) -> (String, Vec<u8>) {
    let mut s = connect(addr);
    // A server that answers early may reset the rest of a long send.
    let _ = s.write_all(request);
    let mut all = Vec::new();
    let _ = s.read_to_end(&mut all);
    let split = all
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .unwrap_or(all.len());
    let head = String::from_utf8_lossy(&all[..split]).into_owned();
    let status = head.lines().next().unwrap_or("").to_string();
    (status, all.get(split + 4..).unwrap_or(&[]).to_vec())
}

fn get(addr: SocketAddr, path: &str) -> (String, Vec<u8>) {
    exchange(
        addr,
        format!("GET {path} HTTP/1.1\r\nHost: x\r\n\r\n").as_bytes(),
    )
}

#[test]
fn idle_and_half_sent_clients_do_not_block_others() {
    let dir = site("idle");
    // Long timeouts: a server that served one connection at a time would
    // keep the GET below waiting at least 3 s behind the first idle client.
    let slow = ServeLimits {
        idle_timeout: Duration::from_secs(3),
        head_timeout: Duration::from_secs(4),
        ..limits()
    };
    let server = serve_with(&dir, "127.0.0.1:0".parse().unwrap(), slow).unwrap();
    // Idle connections (nothing sent) and half-sent requests (no blank line).
    let mut held = Vec::new();
    for i in 0..6 {
        let mut s = connect(server.addr);
        if i % 2 == 1 {
            s.write_all(b"GET / HTTP/1.1\r\nHost: x\r\n").unwrap();
        }
        held.push(s);
    }
    let t = Instant::now();
    let (status, body) = get(server.addr, "/");
    let waited = t.elapsed();
    assert!(status.starts_with("HTTP/1.1 200"), "{status}");
    assert_eq!(body, b"<p>hi</p>");
    println!("GET beside 6 idle or half-sent clients answered in {waited:?}");
    assert!(
        waited < Duration::from_millis(2500),
        "a held connection blocked the GET for {waited:?}"
    );
    // The held ones are closed by the server within its head timeout.
    for mut s in held {
        let t = Instant::now();
        let mut buf = Vec::new();
        let _ = s.read_to_end(&mut buf);
        assert!(t.elapsed() < Duration::from_secs(9), "not closed");
        let text = String::from_utf8_lossy(&buf);
        assert!(buf.is_empty() || text.starts_with("HTTP/1.1 408"), "{text}");
    }
    // A slow-loris client (one header byte every 300 ms, under the idle
    // timeout) is cut off by the head timeout.
    let server = serve_with(&dir, "127.0.0.1:0".parse().unwrap(), limits()).unwrap();
    let mut s = connect(server.addr);
    s.write_all(b"GET / HTTP/1.1\r\n").unwrap();
    let t = Instant::now();
    let mut cut = false;
    while t.elapsed() < Duration::from_secs(5) {
        if s.write_all(b"X").is_err() {
            cut = true;
            break;
        }
        std::thread::sleep(Duration::from_millis(300));
    }
    assert!(cut, "a trickling client was never cut off");
    assert!(get(server.addr, "/").0.starts_with("HTTP/1.1 200"));
}

#[test]
fn over_long_lines_and_header_floods_are_refused() {
    let dir = site("long");
    let server = serve_with(&dir, "127.0.0.1:0".parse().unwrap(), limits()).unwrap();
    // 4 MiB of request line without a newline.
    let mut long = b"GET /".to_vec();
    long.extend(std::iter::repeat_n(b'a', 4 << 20));
    let (status, _) = exchange(server.addr, &long);
    assert!(status.starts_with("HTTP/1.1 414"), "{status}");
    let mut flood = b"GET / HTTP/1.1\r\n".to_vec();
    for i in 0..50 {
        flood.extend(format!("X-{i}: y\r\n").as_bytes());
    }
    flood.extend(b"\r\n");
    assert!(exchange(server.addr, &flood).0.starts_with("HTTP/1.1 431"));
    let mut big = b"GET / HTTP/1.1\r\nX: ".to_vec();
    big.extend(std::iter::repeat_n(b'b', 100_000));
    big.extend(b"\r\n\r\n");
    assert!(exchange(server.addr, &big).0.starts_with("HTTP/1.1 431"));
    // A header block of exactly the limit (4096 bytes with its line
    // ends) is served: the blank line after it is not a header.
    let exactly = |bytes: usize| {
        let mut r = b"GET / HTTP/1.1\r\nX: ".to_vec();
        r.extend(std::iter::repeat_n(b'c', bytes - 5));
        r.extend(b"\r\n\r\n");
        r
    };
    let (status, _) = exchange(server.addr, &exactly(4096));
    assert!(status.starts_with("HTTP/1.1 200"), "{status}");
    let (status, _) = exchange(server.addr, &exactly(4097));
    assert!(status.starts_with("HTTP/1.1 431"), "{status}");
    assert!(
        exchange(server.addr, b"BREW / HTTP/1.1\r\n\r\n")
            .0
            .starts_with("HTTP/1.1 405")
    );
    assert!(
        exchange(server.addr, b"GET /\r\n\r\n")
            .0
            .starts_with("HTTP/1.1 400")
    );
    assert!(
        exchange(server.addr, b"\xff\xfe / HTTP/1.1\r\n\r\n")
            .0
            .starts_with("HTTP/1.1 400")
    );
    assert!(get(server.addr, "/").0.starts_with("HTTP/1.1 200"));
}

#[test]
fn many_connections_at_once_are_served_or_told_busy() {
    let dir = site("many");
    let server = serve_with(&dir, "127.0.0.1:0".parse().unwrap(), limits()).unwrap();
    let addr = server.addr;
    // 40 idle clients fill the cap (16) and beyond: the extra are told 503.
    let idle: Vec<TcpStream> = (0..40).map(|_| connect(addr)).collect();
    std::thread::sleep(Duration::from_millis(100));
    let (status, _) = get(addr, "/");
    assert!(
        status.starts_with("HTTP/1.1 503") || status.starts_with("HTTP/1.1 200"),
        "{status}"
    );
    drop(idle);
    // 100 concurrent GETs: every one ends with 200 (after retries on 503)
    // within a bounded time.
    let t = Instant::now();
    let threads: Vec<_> = (0..100)
        .map(|_| {
            std::thread::spawn(move || {
                for _ in 0..200 {
                    let (status, body) = get(addr, "/");
                    if status.starts_with("HTTP/1.1 200") {
                        assert_eq!(body, b"<p>hi</p>");
                        return true;
                    }
                    assert!(status.starts_with("HTTP/1.1 503"), "{status}");
                    std::thread::sleep(Duration::from_millis(20));
                }
                false
            })
        })
        .collect();
    let ok = threads
        .into_iter()
        .map(|h| h.join().unwrap())
        .filter(|&b| b)
        .count();
    println!("100 concurrent GETs served in {:?}", t.elapsed());
    assert_eq!(ok, 100);
}

/// A client with a 4 KiB receive buffer that reads a large file slowly
/// (about 20 KB/s: each socket write of the server makes a little progress,
/// so the socket's own write timeout never fires) is cut off once it has not
/// taken 64 KiB within the write timeout (1 s here), instead of holding its
/// connection and thread for ever: with one connection allowed, a second
/// client is served (200), not told 503, 3 s later.
#[test]
fn a_client_that_barely_reads_is_cut_off() {
    use rustix::net::{AddressFamily, SocketType, connect, socket, sockopt};
    let dir = site("stall");
    let size = 64usize << 20;
    std::fs::write(dir.join("big.bin"), vec![7u8; size]).unwrap();
    let one = ServeLimits {
        max_connections: 1,
        write_timeout: Duration::from_secs(1),
        ..limits()
    };
    let server = serve_with(&dir, "127.0.0.1:0".parse().unwrap(), one).unwrap();
    let fd = socket(AddressFamily::INET, SocketType::STREAM, None).unwrap();
    sockopt::set_socket_recv_buffer_size(&fd, 4096).unwrap();
    connect(&fd, &server.addr).unwrap();
    let mut slow = TcpStream::from(fd);
    slow.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    slow.write_all(b"GET /big.bin HTTP/1.1\r\nHost: x\r\n\r\n")
        .unwrap();
    let reader = std::thread::spawn(move || {
        let (mut got, mut buf, t) = (0usize, [0u8; 2048], Instant::now());
        while t.elapsed() < Duration::from_secs(6) {
            match slow.read(&mut buf) {
                Ok(0) | Err(_) => break,
                Ok(n) => got += n,
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        got
    });
    std::thread::sleep(Duration::from_secs(3));
    let status = assert_the_connection_was_freed(server.addr);
    let got = reader.join().unwrap();
    println!("the slow client had read {got} of {size} bytes; the next GET: {status}");
}

/// A GET of the index on a server allowing one connection is served (200),
/// so the client before it no longer holds that connection; the status.
fn assert_the_connection_was_freed(addr: SocketAddr) -> String {
    let (status, body) = get(addr, "/index.html");
    assert!(
        status.starts_with("HTTP/1.1 200"),
        "the slow client still held the only connection: {status}"
    );
    assert_eq!(body, b"<p>hi</p>");
    status
}

/// A client that reads steadily, well above the per-chunk floor but far
/// too slowly to finish a large file, is cut off at the response
/// timeout: with one connection allowed, a second client is served (200),
/// not told 503, 3 s after the first asked. Without the whole-response cap
/// the first one would hold the thread for the ~200 s the file takes at its
/// rate.
#[test]
fn a_steady_slow_reader_is_cut_off_at_the_response_timeout() {
    let dir = site("steady");
    let size = 64usize << 20;
    std::fs::write(dir.join("big.bin"), vec![7u8; size]).unwrap();
    let one = ServeLimits {
        max_connections: 1,
        // A floor of 64 KiB in 30 s: this client is far above it.
        write_timeout: Duration::from_secs(30),
        response_timeout: Duration::from_secs(2),
        ..limits()
    };
    let server = serve_with(&dir, "127.0.0.1:0".parse().unwrap(), one).unwrap();
    let mut slow = connect(server.addr);
    slow.write_all(b"GET /big.bin HTTP/1.1\r\nHost: x\r\n\r\n")
        .unwrap();
    let reader = std::thread::spawn(move || {
        // 64 KiB every 0.2 s: 320 KiB/s, for at most 5 s or until the end.
        let (mut got, mut buf, t) = (0usize, vec![0u8; 64 << 10], Instant::now());
        while t.elapsed() < Duration::from_secs(5) {
            let mut chunk = 0;
            while chunk < buf.len() {
                match slow.read(&mut buf[chunk..]) {
                    Ok(0) | Err(_) => break,
                    Ok(n) => chunk += n,
                }
            }
            got += chunk;
            if chunk < buf.len() {
                break;
            }
            std::thread::sleep(Duration::from_millis(200));
        }
        got
    });
    std::thread::sleep(Duration::from_secs(3));
    // What the socket buffers held still arrives after the cut, so when the
    // reader sees the end says little; the thread being free says it all.
    let status = assert_the_connection_was_freed(server.addr);
    let got = reader.join().unwrap();
    println!("the steady client read {got} of {size} bytes; the next GET: {status}");
    assert!(got < size, "the whole file arrived at 320 KiB/s?");
}

#[test]
fn symlinks_percent_names_and_folders() {
    let dir = site("links");
    let outside = dir.parent().unwrap().join("secret-links.txt");
    std::fs::write(&outside, b"secret").unwrap();
    std::os::unix::fs::symlink(&outside, dir.join("leak.txt")).unwrap();
    std::os::unix::fs::symlink("/etc", dir.join("etc")).unwrap();
    std::os::unix::fs::symlink(dir.join("a b.txt"), dir.join("inside.txt")).unwrap();
    let server = serve_with(&dir, "127.0.0.1:0".parse().unwrap(), limits()).unwrap();
    let a = server.addr;
    assert!(get(a, "/leak.txt").0.starts_with("HTTP/1.1 403"));
    assert!(get(a, "/etc/passwd").0.starts_with("HTTP/1.1 403"));
    assert_eq!(get(a, "/inside.txt").1, b"spaced");
    let (status, body) = get(a, "/a%20b.txt");
    assert!(status.starts_with("HTTP/1.1 200"), "{status}");
    assert_eq!(body, b"spaced");
    assert!(
        get(a, "/%2e%2e/secret-links.txt")
            .0
            .starts_with("HTTP/1.1 403")
    );
    assert!(get(a, "/%zz").0.starts_with("HTTP/1.1 400"));
    assert!(get(a, "/%+41.txt").0.starts_with("HTTP/1.1 400"));
    assert_eq!(get(a, "/sub/").1, b"sub");
    assert_eq!(get(a, "/sub").1, b"sub");
    let (status, body) = exchange(a, b"HEAD / HTTP/1.1\r\n\r\n");
    assert!(
        status.starts_with("HTTP/1.1 200") && body.is_empty(),
        "{status}"
    );
}

#[test]
fn help_prints_usage_instead_of_serving_a_folder_named_help() {
    let exe = env!("CARGO_BIN_EXE_unif-web-serve");
    let out = std::process::Command::new(exe)
        .arg("--help")
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("usage: unif-web-serve"), "{text}");
    let out = std::process::Command::new(exe)
        .arg("--bogus")
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown option"));
}

/// A file given as the folder: said as such, not as a folder without an
/// index.html.
#[test]
fn a_file_as_the_folder_is_said() {
    let dir = site("afile");
    let file = dir.join("index.html");
    let e = unif_web::serve::serve(&file, "127.0.0.1:0".parse().unwrap())
        .err()
        .expect("a file is no folder")
        .to_string();
    assert!(e.contains("is not a folder"), "{e}");
}
