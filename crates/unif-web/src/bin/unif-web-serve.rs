//! Serves the built web demo on localhost:
//! `cargo run --release -p unif-web --bin unif-web-serve [-- DIR [PORT]]`
//! (DIR defaults to `target/web`, PORT to 8080).

#[cfg(not(target_arch = "wasm32"))]
const USAGE: &str = "\
usage: unif-web-serve [DIR [PORT]]

Serves the built web demo (scripts/build-web.sh) on http://127.0.0.1:PORT/.
  DIR   the folder to serve (default: target/web); it must hold index.html
  PORT  the TCP port on 127.0.0.1 (default: 8080; 0: any free port)
  -h, --help  this text

Only loopback is served. Limits: 64 connections at once, 10 s per read,
20 s for a request's head, 8 KiB request line, 32 KiB of headers.";

#[cfg(not(target_arch = "wasm32"))]
fn main() -> std::process::ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.iter().any(|a| a == "-h" || a == "--help") {
        println!("{USAGE}");
        return std::process::ExitCode::SUCCESS;
    }
    if let Some(a) = args.iter().find(|a| a.starts_with('-')) {
        eprintln!("error: unknown option '{a}'\n\n{USAGE}");
        return std::process::ExitCode::FAILURE;
    }
    if args.len() > 2 {
        eprintln!("error: at most two arguments (DIR and PORT)\n\n{USAGE}");
        return std::process::ExitCode::FAILURE;
    }
    let mut args = args.into_iter();
    let dir = std::path::PathBuf::from(args.next().unwrap_or_else(|| "target/web".into()));
    let port: u16 = match args.next().map(|p| p.parse()) {
        None => 8080,
        Some(Ok(p)) => p,
        Some(Err(e)) => {
            eprintln!("error: the port must be a number from 0 to 65535: {e}");
            return std::process::ExitCode::FAILURE;
        }
    };
    let addr = std::net::SocketAddr::from(([127, 0, 0, 1], port));
    match unif_web::serve::serve(&dir, addr) {
        Ok(server) => {
            println!("serving {} at {}", dir.display(), server.url());
            println!("(WebGPU needs a secure context: localhost is one; Ctrl-C stops)");
            loop {
                std::thread::park();
            }
        }
        Err(e) => {
            eprintln!("error: cannot serve {} on {addr}: {e}", dir.display());
            std::process::ExitCode::FAILURE
        }
    }
}

#[cfg(target_arch = "wasm32")]
fn main() {}
