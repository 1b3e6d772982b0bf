//! A loopback TCP server for the twin's controller interfaces (the dashboard, the script
//! interface, the Robotiq socket): an accept loop and a thread per connection, stopped and
//! joined on drop, so a test or a stopped twin leaves no socket or thread behind.

use std::io::ErrorKind;
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// How often the accept loop and the connections look at the stop flag.
pub const POLL: Duration = Duration::from_millis(50);

/// A running server. Dropping it stops it and its connections.
#[derive(Debug)]
pub struct TcpServer {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl TcpServer {
    /// Serves on `addr` (port 0 picks one); `serve` runs on its own thread for each
    /// connection, with the stream's read timeout at [`POLL`] and the stop flag to watch.
    pub fn start<F>(addr: SocketAddr, name: &'static str, serve: F) -> std::io::Result<Self>
    where
        F: Fn(TcpStream, &AtomicBool) + Send + Sync + 'static,
    {
        let listener = TcpListener::bind(addr)?;
        listener.set_nonblocking(true)?;
        let addr = listener.local_addr()?;
        let stop = Arc::new(AtomicBool::new(false));
        let serve = Arc::new(serve);
        let thread = {
            let stop = stop.clone();
            std::thread::Builder::new()
                .name(name.into())
                .spawn(move || accept_loop(&listener, name, &stop, &serve))?
        };
        Ok(Self {
            addr,
            stop,
            thread: Some(thread),
        })
    }

    /// The address it serves on.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }
}

impl Drop for TcpServer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn accept_loop<F>(
    listener: &TcpListener,
    name: &'static str,
    stop: &Arc<AtomicBool>,
    serve: &Arc<F>,
) where
    F: Fn(TcpStream, &AtomicBool) + Send + Sync + 'static,
{
    let mut connections = Vec::new();
    while !stop.load(Ordering::Relaxed) {
        match listener.accept() {
            Ok((stream, peer)) => {
                let (stop, serve) = (stop.clone(), serve.clone());
                let _ = stream.set_nonblocking(false);
                let _ = stream.set_read_timeout(Some(POLL));
                let _ = stream.set_nodelay(true);
                match std::thread::Builder::new()
                    .name(format!("{name}-conn"))
                    .spawn(move || serve(stream, &stop))
                {
                    Ok(t) => connections.push(t),
                    Err(e) => tracing::warn!("{name}: cannot serve {peer}: {e}"),
                }
            }
            Err(e) if e.kind() == ErrorKind::WouldBlock => std::thread::sleep(POLL),
            Err(e) => {
                tracing::warn!("{name}: accept: {e}");
                std::thread::sleep(POLL);
            }
        }
        connections.retain(|t| !t.is_finished());
    }
    for t in connections {
        let _ = t.join();
    }
}

/// Reads `stream` line by line and writes back what `answer` says to each, until the peer
/// closes or `stop`; a connection's read timeout only lets it look at the flag.
pub fn serve_lines(
    stream: TcpStream,
    stop: &AtomicBool,
    greeting: Option<&str>,
    mut answer: impl FnMut(&str) -> String,
) {
    use std::io::{BufRead, Write};
    let Ok(mut writer) = stream.try_clone() else {
        return;
    };
    if let Some(g) = greeting
        && writer.write_all(format!("{g}\n").as_bytes()).is_err()
    {
        return;
    }
    let mut reader = std::io::BufReader::new(stream);
    let mut line = String::new();
    while !stop.load(Ordering::Relaxed) {
        match reader.read_line(&mut line) {
            Ok(0) => return,
            Ok(_) if line.ends_with('\n') => {
                let reply = answer(line.trim_end());
                line.clear();
                if writer.write_all(format!("{reply}\n").as_bytes()).is_err() {
                    return;
                }
            }
            Ok(_) => {}
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted
                ) => {}
            Err(_) => return,
        }
        if line.len() > 4096 {
            return; // no line of this protocol is that long: not a client of it
        }
    }
}
