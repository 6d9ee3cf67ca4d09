//! Serves the built web demo on localhost:
//! `cargo run --release -p unif-web --bin unif-web-serve [-- DIR [PORT]]`
//! (DIR defaults to `target/web`, PORT to 8080).

#[cfg(not(target_arch = "wasm32"))]
fn main() -> std::process::ExitCode {
    let mut args = std::env::args().skip(1);
    let dir = std::path::PathBuf::from(args.next().unwrap_or_else(|| "target/web".into()));
    let port: u16 = match args.next().map(|p| p.parse()) {
        None => 8080,
        Some(Ok(p)) => p,
        Some(Err(e)) => {
            eprintln!("error: the port must be a number: {e}");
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
