//! `camera`: the camera bridge, and `camera list|record|snapshot` for commissioning.

use clap::{Parser, Subcommand};
use softjig_camera::cloud::Rays;
use softjig_camera::rs2::{self, Api};
use softjig_camera::service::SERVICE;
use softjig_camera::source::{Next, Origin, Source};
use softjig_shared::config::CellConfig;
use softjig_shared::service::{self, CommonArgs};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The cell's depth camera: an Intel RealSense (D455) through librealsense, or a recording of
/// one played back, as zero-copy clouds on softjig/camera/cloud.
#[derive(Debug, Parser)]
#[command(name = "camera", version)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    /// Play this recording (.db3, or .bag from librealsense before 2.57) instead of the device.
    #[arg(long, value_name = "FILE")]
    from: Option<PathBuf>,
    /// With --from: as fast as the bridge takes the frames, not at the recorded pace.
    #[arg(long, requires = "from")]
    fast: bool,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// The RealSense devices connected: name, serial, firmware, product line.
    List {
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Record the live depth stream (the config's resolution and rate) to a file with
    /// librealsense's recorder.
    Record {
        /// How long, s.
        #[arg(long)]
        seconds: f64,
        /// The recording (.db3).
        #[arg(long, value_name = "FILE")]
        out: PathBuf,
    },
    /// One frame, filtered and deprojected as the bridge does, to a PLY (m, optical frame).
    Snapshot {
        /// The PLY to write.
        #[arg(long, value_name = "FILE")]
        out: PathBuf,
        /// From a recording instead of the device.
        #[arg(long, value_name = "FILE")]
        from: Option<PathBuf>,
        /// Frames to skip first (a live camera's auto-exposure settles in about 15).
        #[arg(long, default_value_t = 0)]
        skip: u32,
    },
}

/// Exit status of bad input: a config, a library or a recording that cannot be used.
const BAD_INPUT: u8 = 2;

/// The cell config (`--topology`, `--config`; its `[camera.realsense]` names the library) and
/// the library.
fn load(common: &CommonArgs) -> Result<(CellConfig, Arc<Api>), String> {
    let (_, cell) = common.load_configs().map_err(|e| e.to_string())?;
    let rs = &cell.camera.realsense;
    let api = Api::load(&rs.library, &rs.preload)?;
    Ok((cell, api))
}

fn list(common: &CommonArgs, json: bool) -> Result<(), String> {
    let (_, api) = load(common)?;
    let version = api.version().map_err(|e| e.to_string())?;
    let ctx = rs2::Context::new(&api).map_err(|e| e.to_string())?;
    let devices = ctx.devices().map_err(|e| e.to_string())?;
    if json {
        println!(
            "{}",
            serde_json::json!({ "librealsense": rs2::version_text(version), "devices": devices })
        );
    } else {
        println!("librealsense {}", rs2::version_text(version));
        if devices.is_empty() {
            println!("no RealSense device connected");
        }
        for d in &devices {
            println!(
                "{}  serial {}  firmware {}  ({})",
                d.name, d.serial, d.firmware, d.product_line
            );
        }
    }
    Ok(())
}

fn record(common: &CommonArgs, seconds: f64, out: PathBuf) -> Result<(), String> {
    if !(seconds.is_finite() && seconds > 0.0) {
        return Err(format!("--seconds {seconds}: must be a positive duration"));
    }
    if out.extension().and_then(|e| e.to_str()) != Some("db3") {
        return Err(format!(
            "--out {}: librealsense 2.57 and newer record .db3 files",
            out.display()
        ));
    }
    let (cell, api) = load(common)?;
    let serial = cell.camera.realsense.serial.clone();
    let mut src = Source::open(
        &api,
        &cell.camera,
        Origin::Record {
            serial,
            out: out.clone(),
        },
    )?;
    let (until, mut frames) = (Instant::now() + Duration::from_secs_f64(seconds), 0u64);
    while Instant::now() < until {
        if src.next(200).map_err(|e| e.to_string())? == Next::Frame {
            frames += 1;
        }
    }
    src.stop().map_err(|e| e.to_string())?;
    println!("recorded {frames} depth frames to {}", out.display());
    Ok(())
}

fn snapshot(
    common: &CommonArgs,
    from: Option<PathBuf>,
    skip: u32,
    out: &std::path::Path,
) -> Result<(), String> {
    let (cell, api) = load(common)?;
    let origin = match from {
        Some(path) => Origin::File {
            path,
            real_time: false,
        },
        None => Origin::Live {
            serial: cell.camera.realsense.serial.clone(),
        },
    };
    let mut src = Source::open(&api, &cell.camera, origin)?;
    let timeout = cell.camera.realsense.frame_timeout_ms as u32;
    let mut seen = 0;
    loop {
        match src.next(timeout).map_err(|e| e.to_string())? {
            Next::Frame if seen == skip => break,
            Next::Frame => seen += 1,
            Next::Timeout => {
                return Err(format!(
                    "no depth frame within camera.realsense.frame_timeout_ms ({timeout} ms)"
                ));
            }
            Next::Ended => return Err(format!("the recording ended after {seen} frames")),
        }
    }
    let view = src.view().ok_or("no frame")?.map_err(|e| e.to_string())?;
    let k = view.intrinsics;
    let rays = Rays::new(k, |u, v| rs2::deproject_ray(src.api(), &k, u, v));
    let range = (
        (cell.camera.min_depth_mm * 1e-3) as f32,
        (cell.camera.max_depth_mm * 1e-3) as f32,
    );
    let points: Vec<_> = (0..rays.len()).map(rays.points(&view, range)).collect();
    let n = softjig_camera::write_ply(
        out,
        &points,
        &[
            format!("softjig camera snapshot, frame {}", view.number),
            format!(
                "{}x{} fx {} fy {} ppx {} ppy {} units_m {}",
                k.width, k.height, k.fx, k.fy, k.ppx, k.ppy, view.units_m
            ),
        ],
    )?;
    println!(
        "wrote {n} of {} points (frame {}) to {}",
        points.len(),
        view.number,
        out.display()
    );
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if cli.command.is_some() {
        service::quiet_broken_pipe();
    }
    let json = matches!(cli.command, Some(Command::List { json: true }));
    let done = |r: Result<(), String>| match r {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => service::fail(&e, json, BAD_INPUT),
    };
    match cli.command {
        Some(Command::List { json }) => done(list(&cli.common, json)),
        Some(Command::Record { seconds, out }) => done(record(&cli.common, seconds, out)),
        Some(Command::Snapshot { out, from, skip }) => {
            done(snapshot(&cli.common, from, skip, &out))
        }
        None => {
            service::init_logging();
            // What can be checked before the process joins the cell is checked here, with exit
            // status 2: the config, the library, the device or the recording.
            let opened = (|| {
                let (_, cell) = cli.common.load_configs().map_err(|e| e.to_string())?;
                let rs = &cell.camera.realsense;
                let api = Api::load(&rs.library, &rs.preload)?;
                let origin = match &cli.from {
                    Some(path) => Origin::File {
                        path: path.clone(),
                        real_time: !cli.fast,
                    },
                    None => Origin::Live {
                        serial: rs.serial.clone(),
                    },
                };
                Source::open(&api, &cell.camera, origin)
            })();
            match opened {
                Ok(source) => {
                    service::exit_code(SERVICE, softjig_camera::service::run(&cli.common, source))
                }
                Err(e) => {
                    tracing::error!("{SERVICE}: {e}");
                    ExitCode::from(BAD_INPUT)
                }
            }
        }
    }
}
