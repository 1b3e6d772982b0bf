//! The twin's robot controller as RTDE sees it: a server on loopback speaking UR's RTDE
//! protocol v2 (`softjig_ur::rtde`), so that a client written for a real UR controller (softjig's
//! robot bridge, PyPI's `ur-rtde`) talks to the twin unchanged.
//!
//! It answers the protocol version (2 only), the controller version (configured: 5.x for an
//! e-Series, 3.x for a CB3), output setups at 1 to 500 Hz (every variable of
//! `softjig_ur::rtde::vars`; `NOT_FOUND` for the rest, with recipe id 0, as the controller does),
//! input setups (`IN_USE` for an input another client writes), start and pause, and streams
//! the output recipe's data packages at its frequency on absolute deadlines. The values come
//! from [`ControllerState`], which the twin's robot model updates; input packages land in
//! [`ControllerInputs`]. A variable the twin does not model streams its type's zero.
//!
//! Limits: one output recipe per connection (as the controller allows one at a time); no
//! text-message replies to bad requests beyond the refusals above; no CB3 protocol v1.

use crate::tcp_server::{POLL, TcpServer};
use softjig_ur::rtde::msg::{Level, Text};
use softjig_ur::rtde::packet::Packet;
use softjig_ur::rtde::value::Value;
use softjig_ur::rtde::{Recipe, Reply, Request, RtdeError, VarType, vars};
use std::collections::HashSet;
use std::io::ErrorKind;
use std::net::{SocketAddr, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// The controller's outputs the twin models. Poses are `x, y, z` (m) and an axis-angle
/// rotation vector (rad), base frame, as RTDE gives them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerState {
    /// Seconds since the controller started.
    pub timestamp_s: f64,
    /// `actual_TCP_pose` (and `target_TCP_pose`).
    pub tcp_pose: [f64; 6],
    /// `actual_TCP_speed` (and `target_TCP_speed`), m/s and rad/s.
    pub tcp_speed: [f64; 6],
    /// `actual_q` (and `target_q`), rad.
    pub q: [f64; 6],
    /// `robot_mode`.
    pub robot_mode: i32,
    /// `safety_mode` (and `safety_status`).
    pub safety_mode: i32,
    /// `safety_status_bits`.
    pub safety_status_bits: u32,
    /// `runtime_state`.
    pub runtime_state: u32,
    /// `robot_status_bits`.
    pub robot_status_bits: u32,
    /// `speed_scaling`.
    pub speed_scaling: f64,
    /// `output_int_register_0..47`.
    pub output_int: [i32; 48],
    /// `output_double_register_0..47`.
    pub output_double: [f64; 48],
}

impl Default for ControllerState {
    fn default() -> Self {
        Self {
            timestamp_s: 0.0,
            tcp_pose: [0.0; 6],
            tcp_speed: [0.0; 6],
            q: [0.0; 6],
            robot_mode: vars::robot_mode::RUNNING,
            safety_mode: vars::safety_mode::NORMAL,
            safety_status_bits: vars::safety_bits::NORMAL_MODE,
            runtime_state: vars::runtime_state::STOPPED,
            robot_status_bits: vars::robot_bits::POWER_ON,
            speed_scaling: 1.0,
            output_int: [0; 48],
            output_double: [0.0; 48],
        }
    }
}

/// What clients wrote to the controller's inputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerInputs {
    /// `input_int_register_0..47`.
    pub int: [i32; 48],
    /// `input_double_register_0..47`.
    pub double: [f64; 48],
    /// `input_bit_registers0_to_31` and `32_to_63`.
    pub bits: u64,
    /// Input packages received.
    pub packages: u64,
}

impl Default for ControllerInputs {
    fn default() -> Self {
        Self {
            int: [0; 48],
            double: [0.0; 48],
            bits: 0,
            packages: 0,
        }
    }
}

#[derive(Debug, Default)]
struct Shared {
    state: ControllerState,
    inputs: ControllerInputs,
    /// Input variables a connection has set up (another asking for one gets `IN_USE`).
    claimed: HashSet<String>,
    /// No data packages until then (a stalled controller).
    stalled_until: Option<Instant>,
    /// Bumped to drop every connection (a pulled cable, a controller reboot).
    generation: u64,
}

#[derive(Debug, Clone)]
struct Handle(Arc<Mutex<Shared>>);

impl Handle {
    fn lock(&self) -> MutexGuard<'_, Shared> {
        // A panicking connection thread leaves consistent plain data; keep serving.
        self.0.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// A running RTDE server. Dropping it stops it (and its connections).
#[derive(Debug)]
pub struct RtdeServer {
    server: TcpServer,
    shared: Handle,
}

/// The controller version a `v` request is answered with (major, minor, bugfix, build).
pub type ControllerVersion = (u32, u32, u32, u32);

impl RtdeServer {
    /// Serves on `addr` (port 0 picks one; see [`addr`](Self::addr)).
    pub fn start(addr: SocketAddr, version: ControllerVersion) -> std::io::Result<Self> {
        let shared = Handle(Arc::new(Mutex::new(Shared::default())));
        let server = {
            let shared = shared.clone();
            TcpServer::start(addr, "rtde", move |stream, stop| {
                let peer = stream.peer_addr().ok();
                if let Err(e) = serve(stream, &shared, stop, version) {
                    tracing::debug!("rtde: {peer:?}: {e}");
                }
            })?
        };
        Ok(Self { server, shared })
    }

    /// The address it serves on.
    pub fn addr(&self) -> SocketAddr {
        self.server.addr()
    }

    /// Updates the outputs (the robot model, at its rate).
    pub fn update(&self, f: impl FnOnce(&mut ControllerState)) {
        f(&mut self.shared.lock().state);
    }

    /// The outputs now.
    pub fn state(&self) -> ControllerState {
        self.shared.lock().state
    }

    /// What clients wrote.
    pub fn inputs(&self) -> ControllerInputs {
        self.shared.lock().inputs
    }

    /// Sends no data packages for `d` (the connections stay open): a stalled controller.
    pub fn stall(&self, d: Duration) {
        self.faults().stall(d);
    }

    /// Closes every connection now (new ones are accepted).
    pub fn drop_connections(&self) {
        self.faults().drop_connections();
    }

    /// A handle for fault injection from another thread.
    pub fn faults(&self) -> RtdeFaults {
        RtdeFaults(self.shared.clone())
    }
}

/// Fault injection into a running [`RtdeServer`].
#[derive(Debug, Clone)]
pub struct RtdeFaults(Handle);

impl RtdeFaults {
    /// See [`RtdeServer::stall`].
    pub fn stall(&self, d: Duration) {
        self.0.lock().stalled_until = Some(Instant::now() + d);
    }

    /// See [`RtdeServer::drop_connections`].
    pub fn drop_connections(&self) {
        self.0.lock().generation += 1;
    }
}

/// The value of output `name` (of type `t`) in `s`.
fn output_value(s: &ControllerState, name: &str, t: VarType) -> Value {
    let reg = |prefix: &str| {
        name.strip_prefix(prefix)
            .and_then(|n| n.parse::<usize>().ok())
    };
    match name {
        "timestamp" => Value::Double(s.timestamp_s),
        "actual_TCP_pose" | "target_TCP_pose" => Value::Vector6d(s.tcp_pose),
        "actual_TCP_speed" | "target_TCP_speed" => Value::Vector6d(s.tcp_speed),
        "actual_q" | "target_q" => Value::Vector6d(s.q),
        "robot_mode" => Value::Int32(s.robot_mode),
        "safety_mode" | "safety_status" => Value::Int32(s.safety_mode),
        "safety_status_bits" => Value::Uint32(s.safety_status_bits),
        "runtime_state" => Value::Uint32(s.runtime_state),
        "robot_status_bits" => Value::Uint32(s.robot_status_bits),
        "speed_scaling" | "target_speed_fraction" => Value::Double(s.speed_scaling),
        "joint_mode" => Value::Vector6Int32([253; 6]), // JOINT_RUNNING_MODE
        _ => match (reg("output_int_register_"), reg("output_double_register_")) {
            (Some(i), _) if i < 48 => Value::Int32(s.output_int[i]),
            (_, Some(i)) if i < 48 => Value::Double(s.output_double[i]),
            _ => t.zero(),
        },
    }
}

/// Stores one input value.
fn store_input(inputs: &mut ControllerInputs, name: &str, v: Value) {
    let reg = |prefix: &str| {
        name.strip_prefix(prefix)
            .and_then(|n| n.parse::<usize>().ok())
    };
    match (v, name) {
        (Value::Uint32(b), "input_bit_registers0_to_31") => {
            inputs.bits = (inputs.bits & !0xFFFF_FFFF) | u64::from(b);
        }
        (Value::Uint32(b), "input_bit_registers32_to_63") => {
            inputs.bits = (inputs.bits & 0xFFFF_FFFF) | (u64::from(b) << 32);
        }
        (Value::Int32(x), _) => {
            if let Some(i) = reg("input_int_register_").filter(|i| *i < 48) {
                inputs.int[i] = x;
            }
        }
        (Value::Double(x), _) => {
            if let Some(i) = reg("input_double_register_").filter(|i| *i < 48) {
                inputs.double[i] = x;
            }
        }
        _ => {}
    }
}

/// One client, until it closes or the server stops.
fn serve(
    stream: TcpStream,
    shared: &Handle,
    stop: &AtomicBool,
    version: ControllerVersion,
) -> Result<(), RtdeError> {
    stream.set_nodelay(true)?;
    stream.set_read_timeout(Some(POLL))?;
    let writer = Arc::new(Mutex::new(stream.try_clone()?));
    let send = |reply: Reply| -> Result<(), RtdeError> {
        let packet = reply.to_packet()?;
        let mut w = writer.lock().unwrap_or_else(|e| e.into_inner());
        packet.write_to(&mut *w)
    };
    let mut stream = stream;
    let mut buf: Vec<u8> = Vec::with_capacity(4096);
    let mut chunk = [0u8; 4096];
    let mut output: Option<(Recipe, f64)> = None;
    let mut inputs: Vec<Recipe> = Vec::new();
    let mut claimed: Vec<String> = Vec::new();
    let streaming = Arc::new(AtomicBool::new(false));
    let mut streamer: Option<std::thread::JoinHandle<()>> = None;
    let mut pending: std::collections::VecDeque<Packet> = std::collections::VecDeque::new();
    let generation = shared.lock().generation;
    let result = 'conn: loop {
        if stop.load(Ordering::Relaxed) {
            break Ok(());
        }
        if shared.lock().generation != generation {
            break Err(RtdeError::Io(
                "dropped by the twin (fault injection)".into(),
            ));
        }
        let Some(packet) = pending.pop_front() else {
            // Bytes in, packets out: a read that times out loses nothing (no partial reads
            // into a packet), and a bad size field closes the connection.
            match std::io::Read::read(&mut stream, &mut chunk) {
                Ok(0) => break Ok(()),
                Ok(n) => buf.extend_from_slice(&chunk[..n]),
                Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => break Err(e.into()),
            }
            loop {
                match Packet::parse(&buf) {
                    Ok(Some((p, used))) => {
                        buf.drain(..used);
                        pending.push_back(p);
                    }
                    Ok(None) => break,
                    Err(e) => break 'conn Err(e),
                }
            }
            continue;
        };
        let request = match Request::decode(&packet) {
            Ok(r) => r,
            Err(e) => {
                let _ = send(Reply::Text(Text {
                    message: e.to_string(),
                    source: "softjig twin".into(),
                    level: Level::Error,
                }));
                continue;
            }
        };
        let r = match request {
            Request::ProtocolVersion(v) => send(Reply::ProtocolVersion {
                accepted: v == softjig_ur::rtde::PROTOCOL_VERSION,
            }),
            Request::UrcontrolVersion => send(Reply::UrcontrolVersion {
                major: version.0,
                minor: version.1,
                bugfix: version.2,
                build: version.3,
            }),
            Request::SetupOutputs {
                frequency,
                variables,
            } => {
                let types: Vec<Option<VarType>> =
                    variables.iter().map(|n| vars::output_type(n)).collect();
                let ok = types.iter().all(Option::is_some)
                    && frequency.is_finite()
                    && frequency > 0.0
                    && frequency <= 500.0
                    && !variables.is_empty();
                let names: Vec<String> = types
                    .iter()
                    .map(|t| t.map_or("NOT_FOUND".to_string(), |t| t.name().to_string()))
                    .collect();
                if ok {
                    let recipe = Recipe::from_setup(1, &variables, &names)?;
                    output = Some((recipe, frequency));
                }
                send(Reply::OutputSetup {
                    recipe: if ok { 1 } else { 0 },
                    types: names,
                })
            }
            Request::SetupInputs { variables } => {
                let mut s = shared.lock();
                let names: Vec<String> = variables
                    .iter()
                    .map(|n| match vars::input_type(n) {
                        None => "NOT_FOUND".to_string(),
                        Some(_) if s.claimed.contains(n) && !claimed.contains(n) => {
                            "IN_USE".to_string()
                        }
                        Some(t) => t.name().to_string(),
                    })
                    .collect();
                let id = (inputs.len() + 2).min(255) as u8;
                let recipe = match Recipe::from_setup(id, &variables, &names) {
                    Ok(r) => {
                        for n in &variables {
                            s.claimed.insert(n.clone());
                            claimed.push(n.clone());
                        }
                        inputs.push(r);
                        id
                    }
                    Err(_) => 0,
                };
                drop(s);
                send(Reply::InputSetup {
                    recipe,
                    types: names,
                })
            }
            Request::Start => match &output {
                Some((recipe, hz)) if streamer.is_none() => {
                    // The reply goes out before the first data package, as the controller's.
                    if let Err(e) = send(Reply::Started { accepted: true }) {
                        break Err(e);
                    }
                    streaming.store(true, Ordering::Relaxed);
                    let (recipe, period) = (recipe.clone(), Duration::from_secs_f64(1.0 / hz));
                    let (writer, shared, streaming) =
                        (writer.clone(), shared.clone(), streaming.clone());
                    streamer = Some(
                        std::thread::Builder::new()
                            .name("rtde-stream".into())
                            .spawn(move || {
                                stream_outputs(&recipe, period, &writer, &shared, &streaming)
                            })
                            .map_err(|e| RtdeError::Io(e.to_string()))?,
                    );
                    Ok(())
                }
                Some(_) => send(Reply::Started { accepted: true }),
                None => send(Reply::Started { accepted: false }),
            },
            Request::Pause => {
                streaming.store(false, Ordering::Relaxed);
                if let Some(t) = streamer.take() {
                    let _ = t.join();
                }
                send(Reply::Paused { accepted: true })
            }
            Request::Data { recipe, values } => {
                if let Some(r) = inputs.iter().find(|r| r.id == recipe) {
                    match r.decode(recipe, &values) {
                        Ok(vals) => {
                            let mut s = shared.lock();
                            for ((name, _), v) in r.variables.iter().zip(vals) {
                                store_input(&mut s.inputs, name, v);
                            }
                            s.inputs.packages += 1;
                            Ok(())
                        }
                        Err(e) => send(Reply::Text(Text {
                            message: format!("input package: {e}"),
                            source: "softjig twin".into(),
                            level: Level::Error,
                        })),
                    }
                } else {
                    Ok(())
                }
            }
            Request::Text(t) => {
                tracing::info!(
                    "rtde: client says ({:?}) {}: {}",
                    t.level,
                    t.source,
                    t.message
                );
                Ok(())
            }
        };
        if let Err(e) = r {
            break Err(e);
        }
    };
    streaming.store(false, Ordering::Relaxed);
    if let Some(t) = streamer {
        let _ = t.join();
    }
    let mut s = shared.lock();
    for n in &claimed {
        s.claimed.remove(n);
    }
    result
}

/// Streams the output recipe's packages at its period, on absolute deadlines, until paused
/// (or the connection ends: its loop clears `streaming` before it returns).
fn stream_outputs(
    recipe: &Recipe,
    period: Duration,
    writer: &Mutex<TcpStream>,
    shared: &Handle,
    streaming: &AtomicBool,
) {
    let mut values: Vec<Value> = recipe.variables.iter().map(|(_, t)| t.zero()).collect();
    let mut frame = Vec::with_capacity(4 + recipe.size());
    let mut next = Instant::now();
    while streaming.load(Ordering::Relaxed) {
        let stalled = {
            let s = shared.lock();
            for ((name, t), v) in recipe.variables.iter().zip(values.iter_mut()) {
                *v = output_value(&s.state, name, *t);
            }
            s.stalled_until.is_some_and(|t| Instant::now() < t)
        };
        // One frame, one write: size, type, recipe id, values.
        frame.clear();
        frame.extend_from_slice(&[
            0,
            0,
            softjig_ur::rtde::packet::kind::DATA_PACKAGE,
            recipe.id,
        ]);
        if recipe.encode_into(&values, &mut frame).is_err() {
            return;
        }
        let Ok(size) = u16::try_from(frame.len()) else {
            tracing::warn!(
                "rtde: an output recipe of {} bytes does not fit a packet",
                frame.len()
            );
            return;
        };
        frame[..2].copy_from_slice(&size.to_be_bytes());
        if !stalled {
            let mut w = writer.lock().unwrap_or_else(|e| e.into_inner());
            let sent = std::io::Write::write_all(&mut *w, &frame);
            drop(w);
            if sent.is_err() {
                return;
            }
        }
        next += period;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else {
            // Late (a busy host): resume from now rather than bursting.
            next = now;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use softjig_ur::rtde::client::Client;

    fn server() -> RtdeServer {
        RtdeServer::start("127.0.0.1:0".parse().unwrap(), (5, 15, 0, 0)).expect("rtde server")
    }

    #[test]
    fn a_client_negotiates_streams_the_outputs_and_writes_the_inputs() {
        let s = server();
        s.update(|st| {
            st.tcp_pose = [0.45, 0.0, 0.25, 3.0, 0.0, 0.0];
            st.output_int[0] = 42;
        });
        let t = Duration::from_secs(2);
        let mut c = Client::connect(s.addr(), t).expect("connect");
        assert_eq!((c.version.major, c.version.minor), (5, 15));
        // A variable the controller lacks is refused by name.
        assert_eq!(
            c.setup_outputs(500.0, &["timestamp", "actual_tcp_pose"])
                .err(),
            Some(RtdeError::NotFound("actual_tcp_pose".into()))
        );
        let out = c
            .setup_outputs(
                500.0,
                &[
                    "timestamp",
                    "actual_TCP_pose",
                    "robot_status_bits",
                    "output_int_register_0",
                ],
            )
            .expect("outputs");
        let inp = c
            .setup_inputs(&["input_int_register_0", "input_double_register_1"])
            .expect("inputs");
        // Another client cannot write those inputs.
        let mut other = Client::connect(s.addr(), t).expect("second client");
        assert_eq!(
            other.setup_inputs(&["input_double_register_1"]).err(),
            Some(RtdeError::InUse("input_double_register_1".into()))
        );
        c.start().expect("start");
        let mut v: Vec<Value> = out.variables.iter().map(|(_, t)| t.zero()).collect();
        c.receive_into(&out, &mut v).expect("a package");
        assert_eq!(v[1], Value::Vector6d([0.45, 0.0, 0.25, 3.0, 0.0, 0.0]));
        assert_eq!(v[2], Value::Uint32(vars::robot_bits::POWER_ON));
        assert_eq!(v[3], Value::Int32(42));
        // The stream follows the model, at its rate.
        s.update(|st| st.tcp_pose[2] = 0.2);
        let t0 = Instant::now();
        let mut n = 0;
        while v[1] != Value::Vector6d([0.45, 0.0, 0.2, 3.0, 0.0, 0.0]) {
            c.receive_into(&out, &mut v).expect("a package");
            n += 1;
            assert!(n < 1000, "the stream never showed the new pose");
        }
        for _ in 0..250 {
            c.receive_into(&out, &mut v).expect("a package");
        }
        // Paced at the recipe's 500 Hz, not sent as fast as the socket takes them (a rate
        // this cannot exceed however slow the machine is).
        let hz = 250.0 / t0.elapsed().as_secs_f64();
        assert!(hz <= 600.0, "{hz} Hz");
        c.send(&inp, &[Value::Int32(7), Value::Double(-1.5)])
            .expect("inputs");
        let t0 = Instant::now();
        while s.inputs().packages == 0 {
            assert!(t0.elapsed() < t, "the input package never arrived");
            std::thread::sleep(Duration::from_millis(1));
        }
        assert_eq!((s.inputs().int[0], s.inputs().double[1]), (7, -1.5));
        // Once the first client is gone, its inputs are free again.
        drop(c);
        let t0 = Instant::now();
        loop {
            let mut again = Client::connect(s.addr(), t).expect("third client");
            match again.setup_inputs(&["input_double_register_1"]) {
                Ok(_) => break,
                Err(e) => assert!(t0.elapsed() < t, "{e}"),
            }
        }
    }

    #[test]
    fn a_wrong_protocol_version_and_garbage_are_refused_not_fatal() {
        let s = server();
        let mut raw = TcpStream::connect(s.addr()).unwrap();
        raw.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
        Request::ProtocolVersion(1)
            .to_packet()
            .unwrap()
            .write_to(&mut raw)
            .unwrap();
        let p = Packet::read_from(&mut raw).unwrap();
        assert_eq!(
            Reply::decode(&p),
            Ok(Reply::ProtocolVersion { accepted: false })
        );
        // A packet of an unknown type: a text message with the reason, the connection stays.
        Packet::new(b'X', vec![1, 2])
            .unwrap()
            .write_to(&mut raw)
            .unwrap();
        let p = Packet::read_from(&mut raw).unwrap();
        assert!(matches!(Reply::decode(&p), Ok(Reply::Text(t)) if t.message.contains("'X'")));
        Request::UrcontrolVersion
            .to_packet()
            .unwrap()
            .write_to(&mut raw)
            .unwrap();
        let p = Packet::read_from(&mut raw).unwrap();
        assert!(matches!(
            Reply::decode(&p),
            Ok(Reply::UrcontrolVersion { major: 5, .. })
        ));
        // A size field below the header closes the connection; the server serves on.
        std::io::Write::write_all(&mut raw, &[0, 1, b'V']).unwrap();
        let mut b = [0u8; 1];
        assert!(matches!(
            std::io::Read::read(&mut raw, &mut b),
            Ok(0) | Err(_)
        ));
        assert!(Client::connect(s.addr(), Duration::from_secs(2)).is_ok());
    }
}
