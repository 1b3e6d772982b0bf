//! `robot`: the robot bridge, `robot probe` for commissioning and `robot dashboard` for the
//! operator's actions.

use clap::{Parser, Subcommand, ValueEnum};
use softjig_robot::gripper::Fingers;
use softjig_robot::service::SERVICE;
use softjig_robot::ur;
use softjig_shared::config::{CellConfig, RobotConfig};
use softjig_shared::service::{self, CommonArgs};
use softjig_ur::dashboard::{self, Command as DashCommand};
use softjig_ur::robotiq;
use std::process::ExitCode;
use std::time::Duration;

/// The arm and its gripper for the cell: a Universal Robots controller over RTDE, softjig's
/// control program, a Robotiq gripper over the URCap's socket.
#[derive(Debug, Parser)]
#[command(name = "robot", version)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Connect, print the controller's version, modes, safety status, TCP pose and the
    /// gripper's state once, and exit (the commissioning check).
    Probe {
        /// The controller's host (default: [robot] host of the config).
        #[arg(long)]
        host: Option<String>,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// An operator's action through the dashboard server; never automatic after a stop.
    Dashboard {
        /// What to do.
        action: Action,
        /// The controller's host (default: [robot] host of the config).
        #[arg(long)]
        host: Option<String>,
    },
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Action {
    PowerOn,
    BrakeRelease,
    UnlockProtectiveStop,
    ClosePopup,
    Status,
}

/// The `[robot]` section of the cell config (`--topology`, `--config`), with `--host`.
fn robot_config(cell: &CellConfig, host: Option<String>) -> RobotConfig {
    let mut r = cell.robot.clone();
    if let Some(h) = host {
        r.host = h;
    }
    r
}

fn probe(cfg: &RobotConfig, stroke_mm: f64, json: bool) -> Result<(), String> {
    use softjig_ur::rtde::client::Client;
    let addr = ur::address(cfg, cfg.rtde_port).map_err(|e| e.0)?;
    let timeout = Duration::from_millis(cfg.connect_timeout_ms);
    let mut c = Client::connect(addr, timeout).map_err(|e| format!("RTDE {addr}: {e}"))?;
    // Outputs only: a probe never claims the inputs a running bridge writes.
    let recipe = c
        .setup_outputs(cfg.rtde_frequency_hz, &ur::OUTPUTS)
        .map_err(|e| format!("RTDE output recipe: {e}"))?;
    c.start().map_err(|e| format!("RTDE start: {e}"))?;
    let mut values: Vec<_> = recipe.variables.iter().map(|(_, t)| t.zero()).collect();
    c.receive_into(&recipe, &mut values)
        .map_err(|e| format!("RTDE data package: {e}"))?;
    let num = |i: usize| values[i].as_f64().unwrap_or(f64::NAN);
    let pose = match values[1] {
        softjig_ur::rtde::Value::Vector6d(p) => p,
        _ => [f64::NAN; 6],
    };
    let v = c.version;
    let (robot_mode, safety_mode) = (num(4) as i32, num(5) as i32);
    let gripper = robotiq_status(cfg, stroke_mm);
    if json {
        let gripper = match &gripper {
            Ok((s, width)) => serde_json::json!({
                "activation": s.activation, "position": s.position, "object": s.object,
                "fault": s.fault, "width_m": width}),
            Err(e) => serde_json::json!({ "error": e }),
        };
        println!(
            "{}",
            serde_json::json!({
                "controller_version": format!("{}.{}.{}.{}", v.major, v.minor, v.bugfix, v.build),
                "robot_mode": robot_mode,
                "robot_mode_name": dashboard::robot_mode_name(robot_mode),
                "safety_mode": safety_mode,
                "safety_mode_name": dashboard::safety_mode_name(safety_mode),
                "safety_status_bits": num(6) as u32,
                "runtime_state": num(7) as u32,
                "program_state": num(9) as i32,
                "tcp_pose_base": pose,
                "gripper": gripper,
            })
        );
    } else {
        println!(
            "{addr}: controller {}.{}.{}.{}, robot mode {robot_mode} ({}), safety {safety_mode} ({})",
            v.major,
            v.minor,
            v.bugfix,
            v.build,
            dashboard::robot_mode_name(robot_mode),
            dashboard::safety_mode_name(safety_mode)
        );
        println!(
            "TCP (base frame): x {:.4} y {:.4} z {:.4} m, rotation vector {:.4} {:.4} {:.4} rad",
            pose[0], pose[1], pose[2], pose[3], pose[4], pose[5]
        );
        match gripper {
            Ok((s, width)) => println!(
                "gripper: active {}, POS {} ({:.1} mm), OBJ {}, FLT {}",
                s.activation == 3,
                s.position,
                width * 1e3,
                s.object,
                s.fault
            ),
            Err(e) => println!("gripper: {e}"),
        }
    }
    Ok(())
}

fn robotiq_status(cfg: &RobotConfig, stroke_mm: f64) -> Result<(robotiq::Status, f64), String> {
    let addr = ur::address(cfg, cfg.gripper_port).map_err(|e| e.0)?;
    let mut g = robotiq::Client::connect(addr, Duration::from_millis(cfg.connect_timeout_ms))
        .map_err(|e| format!("gripper {addr}: {e}"))?;
    let s = g.status().map_err(|e| format!("gripper {addr}: {e}"))?;
    let f = Fingers::from_config(cfg, stroke_mm);
    Ok((s, f.width_at(s.position)))
}

fn dashboard_action(cfg: &RobotConfig, action: Action) -> Result<(), String> {
    let addr = ur::address(cfg, cfg.dashboard_port).map_err(|e| e.0)?;
    let mut d = dashboard::Client::connect(addr, Duration::from_millis(cfg.connect_timeout_ms))
        .map_err(|e| format!("dashboard {addr}: {e}"))?;
    let ask =
        |d: &mut dashboard::Client, c| d.send(c).map_err(|e| format!("dashboard {addr}: {e}"));
    match action {
        Action::PowerOn => println!("{}", ask(&mut d, DashCommand::PowerOn)?),
        Action::BrakeRelease => println!("{}", ask(&mut d, DashCommand::BrakeRelease)?),
        Action::UnlockProtectiveStop => {
            println!("{}", ask(&mut d, DashCommand::UnlockProtectiveStop)?)
        }
        Action::ClosePopup => println!("{}", ask(&mut d, DashCommand::ClosePopup)?),
        Action::Status => {
            for c in [
                DashCommand::RobotMode,
                DashCommand::SafetyStatus,
                DashCommand::ProgramState,
                DashCommand::IsInRemoteControl,
            ] {
                println!("{}", ask(&mut d, c)?);
            }
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if cli.command.is_some() {
        service::quiet_broken_pipe();
    }
    let json = matches!(cli.command, Some(Command::Probe { json: true, .. }));
    let done = |r: Result<(), String>| match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => service::fail(&e, json, 1),
    };
    // An offline command's config is bad input (exit 2); what the controller says is not.
    let cell = || {
        cli.common
            .load_configs()
            .map(|(_, cell)| cell)
            .map_err(|e| service::fail(&e.to_string(), json, 2))
    };
    match cli.command {
        Some(Command::Probe { host, json }) => match cell() {
            Ok(cell) => done(probe(
                &robot_config(&cell, host),
                cell.gripper.stroke_mm,
                json,
            )),
            Err(code) => code,
        },
        Some(Command::Dashboard { action, host }) => match cell() {
            Ok(cell) => done(dashboard_action(&robot_config(&cell, host), action)),
            Err(code) => code,
        },
        None => {
            service::init_logging();
            service::exit_code(SERVICE, softjig_robot::service::run(&cli.common))
        }
    }
}
