//! Where depth frames come from: a RealSense device by serial, or a recording played back
//! (`rs2_config_enable_device_from_file`), through one librealsense pipeline and the
//! post-processing filters `[camera.realsense]` turns on. The same calls serve both: a
//! recording exercises the path a D455 takes.

use crate::rs2::{self, Api, Config, Context, DepthView, Filter, Frame, Pipeline, PipelineProfile};
use softjig_shared::config::{CameraConfig, HOLE_FILLING};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// What the pipeline streams from.
#[derive(Debug, Clone, PartialEq)]
pub enum Origin {
    /// The device with this serial (empty: the first one found).
    Live {
        /// `camera.realsense.serial`.
        serial: String,
    },
    /// A recording (`.db3` from librealsense 2.57+, `.bag` from older ones).
    File {
        /// The recording.
        path: PathBuf,
        /// At the pace it was recorded, or as fast as the bridge takes its frames.
        real_time: bool,
    },
    /// A live device, recorded to `out` while it streams (`camera record`).
    Record {
        /// `camera.realsense.serial`.
        serial: String,
        /// The recording to write.
        out: PathBuf,
    },
}

/// What [`Source::next`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Next {
    /// A depth frame: [`Source::view`] reads it.
    Frame,
    /// No frame within the timeout.
    Timeout,
    /// The recording has been played to its end.
    Ended,
}

/// A started pipeline and its filters.
pub struct Source {
    api: Arc<Api>,
    // Field order is drop order: the frame, the filters and the pipeline go before the context.
    current: Option<Frame>,
    filters: Vec<Filter>,
    profile: Option<PipelineProfile>,
    pipeline: Pipeline,
    config: Config,
    _context: Context,
    origin: Origin,
}

impl std::fmt::Debug for Source {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Source")
            .field("origin", &self.origin)
            .field(
                "filters",
                &self.filters.iter().map(Filter::name).collect::<Vec<_>>(),
            )
            .finish_non_exhaustive()
    }
}

impl Source {
    /// Opens `origin` with the stream and filters of `cam` and starts it. Every failure says
    /// what was opened and why (a missing device, a file with no depth stream, a corrupt one).
    pub fn open(api: &Arc<Api>, cam: &CameraConfig, origin: Origin) -> Result<Self, String> {
        let what = match &origin {
            Origin::Live { serial } | Origin::Record { serial, .. } if serial.is_empty() => {
                "the first RealSense device".to_string()
            }
            Origin::Live { serial } | Origin::Record { serial, .. } => {
                format!("the RealSense device with serial {serial} (camera.realsense.serial)")
            }
            Origin::File { path, .. } => format!("recording {}", path.display()),
        };
        if let Origin::File { path, .. } = &origin {
            check_recording(path)?;
        }
        let err = |e: rs2::Rs2Error| format!("{what}: {e}");
        let context = Context::new(api).map_err(err)?;
        let pipeline = Pipeline::new(&context).map_err(err)?;
        let config = Config::new(api).map_err(err)?;
        match &origin {
            Origin::Live { serial } | Origin::Record { serial, .. } => {
                if !serial.is_empty() {
                    config.enable_device(serial).map_err(err)?;
                }
                config
                    .enable_depth(
                        cam.width_px as i32,
                        cam.height_px as i32,
                        cam.rate_hz.round() as i32,
                    )
                    .map_err(err)?;
                if let Origin::Record { out, .. } = &origin {
                    config.record_to(out).map_err(err)?;
                }
            }
            Origin::File { path, .. } => {
                config.enable_file(path).map_err(err)?;
                config.enable_depth(0, 0, 0).map_err(err)?;
            }
        }
        let filters = filters(api, cam).map_err(err)?;
        let mut source = Self {
            api: api.clone(),
            current: None,
            filters,
            profile: None,
            pipeline,
            config,
            _context: context,
            origin,
        };
        source.start().map_err(|e| match &source.origin {
            Origin::File { .. } if e.message.contains("Failed to open") => {
                format!("{what}: librealsense cannot read it (corrupt, or not a recording) ({e})")
            }
            Origin::File { .. } if e.message.contains("resolve") => {
                format!("{what}: no depth stream (Z16) in it that librealsense can play ({e})")
            }
            Origin::Live { .. } | Origin::Record { .. } if e.message.contains("resolve") => {
                format!(
                    "{what}: not connected, or no {}x{} Z16 depth stream at {} Hz \
                     (camera.width_px, height_px, rate_hz) ({e})",
                    cam.width_px, cam.height_px, cam.rate_hz
                )
            }
            _ => err(e),
        })?;
        Ok(source)
    }

    /// Starts (or restarts) the pipeline.
    fn start(&mut self) -> Result<(), rs2::Rs2Error> {
        let profile = self.pipeline.start(&self.config)?;
        if let Origin::File { real_time, .. } = self.origin {
            profile.set_playback_real_time(real_time)?;
        }
        self.profile = Some(profile);
        Ok(())
    }

    /// Stops the pipeline and starts it again (a device that was unplugged and came back).
    pub fn restart(&mut self) -> Result<(), rs2::Rs2Error> {
        self.current = None;
        if self.profile.take().is_some() {
            let _ = self.pipeline.stop();
        }
        self.start()
    }

    /// True for a recording.
    pub fn is_playback(&self) -> bool {
        matches!(self.origin, Origin::File { .. })
    }

    /// Waits up to `timeout_ms` for the next depth frame and runs it through the filters.
    pub fn next(&mut self, timeout_ms: u32) -> Result<Next, rs2::Rs2Error> {
        self.current = None;
        let Some(set) = self.pipeline.try_wait(timeout_ms)? else {
            let ended = match &self.profile {
                Some(p) if self.is_playback() => p.playback_ended()?,
                _ => false,
            };
            return Ok(if ended { Next::Ended } else { Next::Timeout });
        };
        let Some(mut frame) = set.depth()? else {
            return Ok(Next::Timeout);
        };
        for f in &self.filters {
            frame = f.apply(frame)?;
        }
        self.current = Some(frame);
        Ok(Next::Frame)
    }

    /// The frame [`next`](Self::next) found.
    pub fn view(&self) -> Option<Result<DepthView<'_>, rs2::Rs2Error>> {
        self.current.as_ref().map(Frame::view)
    }

    /// The library, for deprojection.
    pub fn api(&self) -> &Arc<Api> {
        &self.api
    }

    /// Stops the pipeline (a recorder writes its file out here).
    pub fn stop(&mut self) -> Result<(), rs2::Rs2Error> {
        self.current = None;
        match self.profile.take() {
            Some(_) => self.pipeline.stop(),
            None => Ok(()),
        }
    }
}

impl Drop for Source {
    fn drop(&mut self) {
        let _ = self.stop();
    }
}

/// A recording must exist and be a file librealsense reads (`.db3` or `.bag`): checked here so
/// the error names the file, not a C++ exception.
fn check_recording(path: &Path) -> Result<(), String> {
    let meta = std::fs::metadata(path).map_err(|e| format!("recording {}: {e}", path.display()))?;
    if !meta.is_file() {
        return Err(format!("recording {}: not a file", path.display()));
    }
    match path.extension().and_then(|e| e.to_str()) {
        Some("db3" | "bag") => Ok(()),
        _ => Err(format!(
            "recording {}: librealsense plays .db3 (2.57 and newer) or .bag files",
            path.display()
        )),
    }
}

/// The filters `[camera.realsense]` turns on, in librealsense's recommended order.
fn filters(api: &Arc<Api>, cam: &CameraConfig) -> Result<Vec<Filter>, rs2::Rs2Error> {
    let rs = &cam.realsense;
    let mut out = Vec::new();
    if rs.decimation > 1 {
        out.push(Filter::new(
            api,
            "decimation",
            &[(rs2::OPTION_FILTER_MAGNITUDE, rs.decimation as f32)],
        )?);
    }
    if rs.spatial_filter {
        out.push(Filter::new(api, "spatial", &[])?);
    }
    if rs.temporal_filter {
        out.push(Filter::new(api, "temporal", &[])?);
    }
    if let Some(mode) = HOLE_FILLING.iter().position(|m| *m == rs.hole_filling)
        && mode > 0
    {
        out.push(Filter::new(
            api,
            "hole_filling",
            &[(rs2::OPTION_HOLES_FILL, (mode - 1) as f32)],
        )?);
    }
    Ok(out)
}
