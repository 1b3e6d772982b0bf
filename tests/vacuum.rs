//! The vacuum driver over its real protocol path, Modbus TCP on loopback:
//! * the `vacuum` process against the twin's I/O module (written here, with its pneumatic
//!   model): reset pulse timing, jam, leak, sensor out of range, the server restarted mid-hold,
//!   venting on SIGINT;
//! * the driver and `vacuum probe` against pymodbus's server, a peer no one here wrote
//!   (installed into `target/venv` by `cargo xtask test`).

use iceoryx2::prelude::*;
use softjig_shared::config::{CellConfig, IoConfig, RegisterKind};
use softjig_shared::ipc::{self, Ipc, Pub, Sub};
use softjig_shared::topics::{VacuumCommands, VacuumStates};
use softjig_shared::*;
use softjig_simcell::io_module::{IoModuleServer, RegisterMap};
use softjig_simcell::pneumatics::PneumaticParams;
use softjig_tests::{
    ChildGuard, InstanceGuard, TempDir, bin_dir, cell_config_with_port, free_port,
    sim_topology_file, spawn_service, unique_instance, workspace_root,
};
use softjig_vacuum::driver::{Driver, DriverConfig};
use softjig_vacuum::modbus::{IoModule, ModbusIo, ModbusTarget};
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use tokio_modbus::client::sync::{Reader, Writer};

/// Waits for vacuum states until `accept` returns true, at most `limit`; returns that state.
fn wait_state(
    states: &Sub<VacuumStates>,
    limit: Duration,
    mut accept: impl FnMut(&VacuumState) -> bool,
) -> VacuumState {
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .expect("waitset");
    let _g = waitset
        .attach_notification(states.listener())
        .expect("attach");
    let start = Instant::now();
    let mut last = None;
    while start.elapsed() < limit {
        states.clear_events();
        while let Some(s) = states.take().expect("receive") {
            if accept(&s) {
                return s;
            }
            last = Some(s);
        }
        waitset
            .wait_and_process_once_with_timeout(
                |_| CallbackProgression::Continue,
                limit.saturating_sub(start.elapsed()),
            )
            .expect("wait");
    }
    panic!("no matching vacuum state within {limit:?}; last: {last:?}");
}

/// The `vacuum` process against the twin's I/O module (in this process), over Modbus TCP on
/// loopback, with the supervisor's ports to command it and read its states.
struct Rig {
    server: IoModuleServer,
    vacuum: ChildGuard,
    commands: Pub<VacuumCommands>,
    states: Sub<VacuumStates>,
    node: iceoryx2::node::Node<Ipc>,
    instance: String,
    _dir: TempDir,
    _cleanup: InstanceGuard,
}

impl Rig {
    fn start(tag: &str) -> Self {
        let dir = TempDir::new(tag);
        let io = CellConfig::default().io;
        let server = IoModuleServer::start(
            "127.0.0.1:0".parse().expect("addr"),
            RegisterMap::from_config(&io),
            PneumaticParams::default(),
        )
        .expect("I/O module");
        let config = cell_config_with_port(&dir, server.addr().port());
        let instance = unique_instance(tag);
        let cleanup = InstanceGuard(instance.clone());
        let node = ipc::node(&instance, ServiceId::Supervisor, false).expect("node");
        let commands = Pub::<VacuumCommands>::open(&node).expect("commands");
        let states = Sub::<VacuumStates>::open(&node).expect("states");
        let vacuum = spawn_service(
            "vacuum",
            &sim_topology_file(),
            &instance,
            &["--config".as_ref(), config.as_os_str()],
        );
        Self {
            server,
            vacuum,
            commands,
            states,
            node,
            instance,
            _dir: dir,
            _cleanup: cleanup,
        }
    }

    fn send(&self, id: u64, action: VacuumAction) {
        self.commands
            .send(VacuumCommand {
                command_id: id,
                action,
            })
            .expect("command");
    }

    /// SIGINT, exit 0, then nothing of the instance left.
    fn stop(self) -> IoModuleServer {
        let Rig {
            server,
            mut vacuum,
            commands,
            states,
            node,
            instance,
            ..
        } = self;
        // SAFETY: signalling the child we started.
        unsafe { libc::kill(vacuum.0.id() as i32, libc::SIGINT) };
        assert!(vacuum.0.wait().expect("exit").success());
        drop((commands, states, node));
        ipc::remove_instance(&instance).expect("cleanup");
        assert!(ipc::leftovers(&instance).expect("scan").is_empty());
        server
    }
}

#[test]
fn the_vacuum_process_drives_the_twins_io_module() {
    let mut rig = Rig::start("vac");
    let io = CellConfig::default().io;
    let (states, server) = (&rig.states, &mut rig.server);
    let send = |id: u64, action: VacuumAction| {
        rig.commands
            .send(VacuumCommand {
                command_id: id,
                action,
            })
            .expect("command");
    };
    wait_state(states, Duration::from_secs(20), |s| {
        s.phase == VacuumPhase::Vented && s.fault == VacuumFault::None
    });

    // Reset: the pulse's length as the driver reports it.
    send(1, VacuumAction::Reset);
    let began = wait_state(states, Duration::from_secs(5), |s| {
        s.command_id == 1 && s.phase == VacuumPhase::Resetting
    });
    assert!(began.reset_valve && !began.vacuum_valve, "{began:?}");
    let ended = wait_state(states, Duration::from_secs(5), |s| {
        s.command_id == 1 && s.phase == VacuumPhase::Vented
    });
    let pulse_ms = (ended.stamp_ns - began.stamp_ns) as f64 * 1e-6;
    assert!(
        (pulse_ms - io.reset_pulse_ms as f64).abs() <= 60.0,
        "reset pulse {pulse_ms} ms"
    );
    assert_eq!(server.valves(), (false, false));

    // Jam, then a leak.
    send(2, VacuumAction::Jam);
    let jammed = wait_state(states, Duration::from_secs(8), |s| {
        s.command_id == 2 && s.jammed
    });
    assert!(
        jammed.pressure_pa <= -90_000.0 && jammed.vacuum_valve,
        "{jammed:?}"
    );
    server.set_leak(25_000.0);
    let leak = wait_state(states, Duration::from_secs(3), |s| {
        s.fault != VacuumFault::None
    });
    assert_eq!(
        (leak.fault, leak.jammed),
        (VacuumFault::Leak, false),
        "{leak:?}"
    );
    server.set_leak(0.0);

    // Jam again, then the module restarts mid-hold: a fault at once, never a false jammed.
    send(3, VacuumAction::Jam);
    wait_state(states, Duration::from_secs(8), |s| {
        s.command_id == 3 && s.jammed
    });
    server.restart().expect("restart the I/O module");
    let lost = wait_state(states, Duration::from_secs(3), |s| {
        s.fault != VacuumFault::None
    });
    assert_eq!(
        (lost.fault, lost.jammed),
        (VacuumFault::ConnectionLost, false),
        "{lost:?}"
    );
    let deadline = Instant::now() + Duration::from_millis(800);
    wait_state(states, Duration::from_secs(2), |s| {
        assert!(!s.jammed, "claimed jammed after a lost connection: {s:?}");
        Instant::now() > deadline
    });
    // A new command resumes over the new connection.
    send(4, VacuumAction::Jam);
    wait_state(states, Duration::from_secs(10), |s| {
        s.command_id == 4 && s.jammed
    });

    // A broken sensor.
    server.override_sensor(Some(0)); // −150 kPa: below absolute vacuum
    let broken = wait_state(states, Duration::from_secs(3), |s| {
        s.fault != VacuumFault::None
    });
    assert_eq!(
        (broken.fault, broken.jammed),
        (VacuumFault::SensorOutOfRange, false),
        "{broken:?}"
    );
    server.override_sensor(None);

    // SIGINT vents the jig and exits 0.
    assert!(server.valves().0, "vacuum valve on before the exit");
    let server = rig.stop();
    assert_eq!(
        server.valves(),
        (false, false),
        "the driver left a valve open on exit"
    );
}

/// The robustness issue's peer faults, against the twin's I/O module: a module late for
/// 150 ms is asked again and the jam goes on (the stall counted); a module that reboots without
/// dropping the connection (its outputs off) has its valves written again within a state period
/// and the jam is kept; a module silent for 2 s is `ConnectionLost` within the stall budget and
/// 100 ms.
#[test]
fn a_late_module_is_asked_again_a_reset_one_rewritten_a_silent_one_lost() {
    let rig = Rig::start("vacst");
    let io = CellConfig::default().io;
    let (states, server) = (&rig.states, &rig.server);
    wait_state(states, Duration::from_secs(20), |s| {
        s.phase == VacuumPhase::Vented && s.fault == VacuumFault::None
    });
    rig.send(1, VacuumAction::Jam);
    wait_state(states, Duration::from_secs(8), |s| {
        s.command_id == 1 && s.jammed
    });

    // Late for 150 ms: no fault, the jam holds, the stall is counted once it answers.
    server.stall(Duration::from_millis(150));
    let survived = wait_state(states, Duration::from_secs(3), |s| {
        assert!(
            s.fault == VacuumFault::None && s.jammed,
            "a 150 ms stall was taken for a lost module: {s:?}"
        );
        s.stalls_survived >= 1
    });
    assert_eq!(survived.stalls_survived, 1);
    let quiet = Instant::now() + Duration::from_millis(500);
    wait_state(states, Duration::from_secs(2), |s| {
        assert!(
            s.fault == VacuumFault::None && s.jammed,
            "after the stall: {s:?}"
        );
        Instant::now() > quiet
    });

    // Its outputs reset under the driver: written again within a state period, the jam kept.
    let period_ms = 1e3 / io.state_rate_hz;
    let reset_at = time::monotonic_ns();
    server.reset_outputs();
    let rewritten = wait_state(states, Duration::from_secs(2), |s| s.valve_reasserts >= 1);
    let ms = time::monotonic_ns().saturating_sub(reset_at) as f64 * 1e-6;
    assert!(
        ms <= 2.0 * period_ms + 20.0,
        "valves written again {ms:.0} ms after the reset (state period {period_ms} ms)"
    );
    assert!(rewritten.vacuum_valve && rewritten.jammed, "{rewritten:?}");
    assert!(server.valves().0, "the vacuum valve is on again");
    let quiet = Instant::now() + Duration::from_millis(1000);
    wait_state(states, Duration::from_secs(3), |s| {
        assert!(
            s.fault == VacuumFault::None && s.jammed,
            "the jam was lost after the re-assertion: {s:?}"
        );
        Instant::now() > quiet
    });

    // Silent for 2 s: lost within the budget (+ 100 ms), with the reason.
    let stall_at = time::monotonic_ns();
    server.stall(Duration::from_millis(2000));
    let lost = wait_state(states, Duration::from_secs(3), |s| {
        s.fault != VacuumFault::None
    });
    let ms = time::monotonic_ns().saturating_sub(stall_at) as f64 * 1e-6;
    assert_eq!(
        (lost.fault, lost.jammed),
        (VacuumFault::ConnectionLost, false),
        "{lost:?}"
    );
    assert!(
        lost.reason.as_str().contains("stall budget"),
        "{}",
        lost.reason
    );
    assert!(
        ms <= (io.stall_budget_ms + 100) as f64,
        "lost {ms:.0} ms after the module fell silent (budget {} ms)",
        io.stall_budget_ms
    );
    assert!(
        ms >= io.stall_budget_ms as f64 - period_ms,
        "lost after only {ms:.0} ms"
    );

    rig.stop();
}

fn venv_python() -> std::path::PathBuf {
    let python = workspace_root().join("target/venv/bin/python");
    assert!(
        python.is_file(),
        "{} is missing: `cargo xtask test` creates target/venv with pymodbus",
        python.display()
    );
    python
}

#[test]
fn the_driver_and_probe_interoperate_with_pymodbus() {
    let port = free_port();
    let mut peer = ChildGuard(
        Command::new(venv_python())
            .arg(workspace_root().join("tests/support/pymodbus_server.py"))
            .arg(port.to_string())
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .expect("start the pymodbus server"),
    );
    let mut line = String::new();
    BufReader::new(peer.0.stdout.take().expect("stdout"))
        .read_line(&mut line)
        .expect("read");
    assert_eq!(line.trim(), "ready", "pymodbus server did not start");

    // pymodbus holds plain registers: the pressure sensor is a holding register here, and the
    // test plays the sensor by writing it.
    let dir = TempDir::new("pym");
    let mut cell = CellConfig::default();
    cell.io = IoConfig {
        port,
        pressure_register: 3,
        pressure_register_kind: RegisterKind::Holding,
        vacuum_valve_coil: 5,
        reset_valve_coil: 6,
        ..cell.io
    };
    let text = softjig_shared::config::to_toml(&cell).expect("serialise the cell config");
    let config = dir.write("cell.toml", &text);
    CellConfig::load(&config).expect("valid config");
    let target = ModbusTarget::from_config(&cell.io, None, None, None).expect("target");
    let raw = |pa: f64| {
        ((pa * 1e-3 - cell.io.pressure_offset_kpa) / cell.io.pressure_scale_kpa_per_count).round()
            as u16
    };
    let mut sensor =
        tokio_modbus::client::sync::tcp::connect_slave(target.addr, tokio_modbus::Slave(1))
            .expect("test client");
    let mut set_pressure = |pa: f64| {
        sensor
            .write_single_register(3, raw(pa))
            .expect("write")
            .expect("no exception");
    };
    set_pressure(-50_000.0);

    let out = Command::new(bin_dir().join("vacuum"))
        .args([
            "probe",
            "--host",
            "127.0.0.1",
            "--port",
            &port.to_string(),
            "--unit-id",
            "1",
            "--json",
        ])
        .arg("--topology")
        .arg(sim_topology_file())
        .arg("--config")
        .arg(&config)
        .output()
        .expect("run vacuum probe");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let probe: serde_json::Value = serde_json::from_slice(&out.stdout).expect("probe JSON");
    assert!(
        (probe["pressure_pa"].as_f64().expect("pressure") + 50_000.0).abs() < 10.0,
        "{probe}"
    );
    assert_eq!(
        (
            probe["vacuum_valve"].as_bool(),
            probe["reset_valve"].as_bool()
        ),
        (Some(false), Some(false))
    );

    let mut io = ModbusIo::connect(&target).expect("driver connects");
    let mut driver = Driver::new(DriverConfig::from_cell(&cell));
    let start = Instant::now();
    let now = || start.elapsed().as_nanos() as u64;
    driver.command(
        &VacuumCommand {
            command_id: 1,
            action: VacuumAction::Jam,
        },
        now(),
    );
    let step = |driver: &mut Driver, io: &mut ModbusIo| {
        let p = io.read_pressure_pa().expect("read pressure");
        let v = driver.update(p, now());
        io.write_valves(v).expect("write valves");
    };
    step(&mut driver, &mut io);
    let mut checker =
        tokio_modbus::client::sync::tcp::connect_slave(target.addr, tokio_modbus::Slave(1))
            .expect("checker");
    let coils = checker
        .read_coils(5, 2)
        .expect("read")
        .expect("no exception");
    assert_eq!(
        coils,
        vec![true, false],
        "the vacuum valve coil is on at the peer"
    );

    set_pressure(-92_000.0);
    while driver.phase() != VacuumPhase::Jammed {
        step(&mut driver, &mut io);
        assert!(
            start.elapsed() < Duration::from_secs(5),
            "never jammed: {:?}",
            driver.state(0, None)
        );
    }
    set_pressure(-70_000.0); // the jam is lost
    step(&mut driver, &mut io);
    let s = driver.state(0, None);
    assert_eq!((s.fault, s.jammed), (VacuumFault::Leak, false), "{s:?}");
    assert!(
        io.read_valves().expect("valves").vacuum,
        "a leak keeps the pump on"
    );
}
