//! librealsense2's C API (`rs.h`), loaded at run time with `libloading`: the crate builds on any
//! machine, and a cell without librealsense fails at start with a message saying what to
//! install. Only the few functions the bridge uses are declared, with the signatures of
//! librealsense 2.56–2.59's headers. Every call takes an `rs2_error**`; [`Api::call`] turns a
//! set error into an [`Rs2Error`] naming the function that failed.

use libloading::os::unix::{Library, RTLD_GLOBAL, RTLD_NOW};
use std::ffi::{CStr, CString, c_char, c_float, c_int, c_uint, c_ulonglong, c_void};
use std::path::Path;
use std::ptr::{NonNull, null_mut};
use std::sync::Arc;

/// The API version this bridge was written against: librealsense 2.59.1 (`RS2_API_VERSION`).
pub const WRITTEN_FOR: i32 = 25901;
/// The oldest librealsense whose C API has every function declared here with these signatures.
pub const OLDEST: i32 = 25000;

macro_rules! opaque {
    ($($name:ident),*) => {$(
        /// An opaque librealsense handle.
        #[repr(C)]
        #[derive(Debug)]
        pub struct $name { _private: [u8; 0] }
    )*};
}
opaque!(
    RsError,
    RsContext,
    RsDeviceList,
    RsDevice,
    RsPipeline,
    RsPipelineProfile,
    RsConfig,
    RsFrame,
    RsStreamProfile,
    RsProcessingBlock,
    RsFrameQueue,
    RsOptions
);

/// `rs2_intrinsics`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Intrinsics {
    /// Image width, px.
    pub width: c_int,
    /// Image height, px.
    pub height: c_int,
    /// Principal point x, px.
    pub ppx: c_float,
    /// Principal point y, px.
    pub ppy: c_float,
    /// Focal length x, px.
    pub fx: c_float,
    /// Focal length y, px.
    pub fy: c_float,
    /// `rs2_distortion`.
    pub model: c_int,
    /// Distortion coefficients.
    pub coeffs: [c_float; 5],
}

/// `rs2_stream`: depth.
pub const STREAM_DEPTH: c_int = 1;
/// `rs2_format`: 16-bit linear depth.
pub const FORMAT_Z16: c_int = 1;
/// `rs2_camera_info` values.
pub const INFO_NAME: c_int = 0;
/// See [`INFO_NAME`].
pub const INFO_SERIAL_NUMBER: c_int = 1;
/// See [`INFO_NAME`].
pub const INFO_FIRMWARE_VERSION: c_int = 2;
/// See [`INFO_NAME`].
pub const INFO_PRODUCT_LINE: c_int = 10;
/// `rs2_extension` values.
pub const EXTENSION_COMPOSITE_FRAME: c_int = 10;
/// See [`EXTENSION_COMPOSITE_FRAME`].
pub const EXTENSION_DEPTH_FRAME: c_int = 12;
/// See [`EXTENSION_COMPOSITE_FRAME`].
pub const EXTENSION_PLAYBACK: c_int = 16;
/// `rs2_option` values the filters take.
pub const OPTION_FILTER_MAGNITUDE: c_int = 36;
/// See [`OPTION_FILTER_MAGNITUDE`].
pub const OPTION_HOLES_FILL: c_int = 39;
/// `rs2_playback_status`: all data read.
pub const PLAYBACK_STATUS_STOPPED: c_int = 3;

type E = *mut *mut RsError;

macro_rules! api {
    ($($name:ident: fn($($arg:ty),*) $(-> $ret:ty)?;)*) => {
        /// The loaded library and the functions the bridge calls.
        #[allow(non_snake_case, missing_docs)]
        pub struct Api {
            _preloaded: Vec<Library>,
            _library: Library,
            $(pub $name: unsafe extern "C" fn($($arg),*) $(-> $ret)?,)*
        }

        impl Api {
            /// Looks every function up in `library`; a missing one is named.
            fn resolve(library: Library, preloaded: Vec<Library>, path: &str) -> Result<Self, String> {
                $(
                    // SAFETY: the symbol is declared with the signature of librealsense's header;
                    // the pointer stays valid while `_library` is loaded (it lives in `Self`).
                    let $name = unsafe {
                        *library
                            .get::<unsafe extern "C" fn($($arg),*) $(-> $ret)?>(
                                concat!(stringify!($name), "\0").as_bytes(),
                            )
                            .map_err(|e| format!(
                                "{path} has no {}: not librealsense2, or one older than 2.50 ({e})",
                                stringify!($name)
                            ))?
                    };
                )*
                Ok(Self { _preloaded: preloaded, _library: library, $($name,)* })
            }
        }
    };
}

api! {
    rs2_get_api_version: fn(E) -> c_int;
    rs2_get_error_message: fn(*const RsError) -> *const c_char;
    rs2_get_failed_function: fn(*const RsError) -> *const c_char;
    rs2_get_failed_args: fn(*const RsError) -> *const c_char;
    rs2_free_error: fn(*mut RsError);
    rs2_create_context: fn(c_int, E) -> *mut RsContext;
    rs2_delete_context: fn(*mut RsContext);
    rs2_query_devices: fn(*const RsContext, E) -> *mut RsDeviceList;
    rs2_get_device_count: fn(*const RsDeviceList, E) -> c_int;
    rs2_delete_device_list: fn(*mut RsDeviceList);
    rs2_create_device: fn(*const RsDeviceList, c_int, E) -> *mut RsDevice;
    rs2_delete_device: fn(*mut RsDevice);
    rs2_supports_device_info: fn(*const RsDevice, c_int, E) -> c_int;
    rs2_get_device_info: fn(*const RsDevice, c_int, E) -> *const c_char;
    rs2_create_pipeline: fn(*mut RsContext, E) -> *mut RsPipeline;
    rs2_delete_pipeline: fn(*mut RsPipeline);
    rs2_pipeline_start_with_config: fn(*mut RsPipeline, *mut RsConfig, E) -> *mut RsPipelineProfile;
    rs2_pipeline_stop: fn(*mut RsPipeline, E);
    rs2_pipeline_try_wait_for_frames: fn(*mut RsPipeline, *mut *mut RsFrame, c_uint, E) -> c_int;
    rs2_pipeline_profile_get_device: fn(*mut RsPipelineProfile, E) -> *mut RsDevice;
    rs2_delete_pipeline_profile: fn(*mut RsPipelineProfile);
    rs2_create_config: fn(E) -> *mut RsConfig;
    rs2_delete_config: fn(*mut RsConfig);
    rs2_config_enable_stream: fn(*mut RsConfig, c_int, c_int, c_int, c_int, c_int, c_int, E);
    rs2_config_enable_device: fn(*mut RsConfig, *const c_char, E);
    rs2_config_enable_device_from_file_repeat_option: fn(*mut RsConfig, *const c_char, c_int, E);
    rs2_config_enable_record_to_file: fn(*mut RsConfig, *const c_char, E);
    rs2_playback_device_set_real_time: fn(*const RsDevice, c_int, E);
    rs2_playback_device_get_current_status: fn(*const RsDevice, E) -> c_int;
    rs2_is_device_extendable_to: fn(*const RsDevice, c_int, E) -> c_int;
    rs2_release_frame: fn(*mut RsFrame);
    rs2_is_frame_extendable_to: fn(*const RsFrame, c_int, E) -> c_int;
    rs2_embedded_frames_count: fn(*mut RsFrame, E) -> c_int;
    rs2_extract_frame: fn(*mut RsFrame, c_int, E) -> *mut RsFrame;
    rs2_get_frame_data: fn(*const RsFrame, E) -> *const c_void;
    rs2_get_frame_width: fn(*const RsFrame, E) -> c_int;
    rs2_get_frame_height: fn(*const RsFrame, E) -> c_int;
    rs2_get_frame_stride_in_bytes: fn(*const RsFrame, E) -> c_int;
    rs2_get_frame_bits_per_pixel: fn(*const RsFrame, E) -> c_int;
    rs2_get_frame_number: fn(*const RsFrame, E) -> c_ulonglong;
    rs2_get_frame_timestamp: fn(*const RsFrame, E) -> f64;
    rs2_depth_frame_get_units: fn(*const RsFrame, E) -> c_float;
    rs2_get_frame_stream_profile: fn(*const RsFrame, E) -> *const RsStreamProfile;
    rs2_get_video_stream_intrinsics: fn(*const RsStreamProfile, *mut Intrinsics, E);
    rs2_deproject_pixel_to_point: fn(*mut c_float, *const Intrinsics, *const c_float, c_float);
    rs2_create_decimation_filter_block: fn(E) -> *mut RsProcessingBlock;
    rs2_create_spatial_filter_block: fn(E) -> *mut RsProcessingBlock;
    rs2_create_temporal_filter_block: fn(E) -> *mut RsProcessingBlock;
    rs2_create_hole_filling_filter_block: fn(E) -> *mut RsProcessingBlock;
    rs2_delete_processing_block: fn(*mut RsProcessingBlock);
    rs2_set_option: fn(*const RsOptions, c_int, c_float, E);
    rs2_create_frame_queue: fn(c_int, E) -> *mut RsFrameQueue;
    rs2_delete_frame_queue: fn(*mut RsFrameQueue);
    rs2_start_processing_queue: fn(*mut RsProcessingBlock, *mut RsFrameQueue, E);
    rs2_process_frame: fn(*mut RsProcessingBlock, *mut RsFrame, E);
    rs2_try_wait_for_frame: fn(*mut RsFrameQueue, c_uint, *mut *mut RsFrame, E) -> c_int;
}

impl std::fmt::Debug for Api {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("librealsense2::Api")
    }
}

/// A failed librealsense call: the function, its arguments and librealsense's message.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{function}({args}): {message}")]
pub struct Rs2Error {
    /// The C function that failed.
    pub function: String,
    /// Its arguments, as librealsense prints them.
    pub args: String,
    /// Why.
    pub message: String,
}

fn text(p: *const c_char) -> String {
    if p.is_null() {
        String::new()
    } else {
        // SAFETY: librealsense returns NUL-terminated strings that live as long as their owner
        // (the error, the device), which outlives this copy.
        unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
    }
}

/// A version as librealsense encodes it (`major*10000 + minor*100 + patch`), as text.
pub fn version_text(v: i32) -> String {
    format!("{}.{}.{}", v / 10000, v / 100 % 100, v % 100)
}

impl Api {
    /// Loads `preload` (each `RTLD_GLOBAL`, in order) and then `library`, resolves the functions
    /// and checks the library's API version.
    pub fn load(library: &str, preload: &[String]) -> Result<Arc<Self>, String> {
        let install = "install librealsense (Intel's packages: `apt install librealsense2`, see \
                       docs/camera.md) or set camera.realsense.library to its path";
        let mut preloaded = Vec::new();
        for p in preload {
            // SAFETY: loading a shared object runs its initialisers; these are the libraries the
            // config names for this purpose.
            let lib = unsafe { Library::open(Some(p), RTLD_NOW | RTLD_GLOBAL) }
                .map_err(|e| format!("camera.realsense.preload {p:?}: cannot load it: {e}"))?;
            preloaded.push(lib);
        }
        // SAFETY: as above, for the library the config names as librealsense2.
        let lib = unsafe { Library::open(Some(library), RTLD_NOW) }.map_err(|e| {
            let missing = library.contains('/') && !Path::new(library).exists();
            format!(
                "cannot load librealsense2 from camera.realsense.library {library:?}{}: {e}; {install}",
                if missing { " (no such file)" } else { "" }
            )
        })?;
        // The version first, so an incompatible library is named as such, not by whichever
        // function it lacks.
        // SAFETY: `rs2_get_api_version(rs2_error**)` as rs.h declares it; called while `lib`
        // is loaded.
        let version = unsafe {
            let get = lib
                .get::<unsafe extern "C" fn(E) -> c_int>(b"rs2_get_api_version\0")
                .map_err(|e| {
                    format!(
                        "{library} is not librealsense2 (no rs2_get_api_version: {e}); {install}"
                    )
                })?;
            let mut err: *mut RsError = null_mut();
            get(&mut err)
        };
        if !(OLDEST..30000).contains(&version) {
            return Err(format!(
                "{library} is librealsense {}: this bridge was written for {} and works with \
                 2.{}..3.0 (the C API it declares); {install}",
                version_text(version),
                version_text(WRITTEN_FOR),
                OLDEST / 100 % 100
            ));
        }
        let api = Self::resolve(lib, preloaded, library)?;
        Ok(Arc::new(api))
    }

    /// The library's API version (`rs2_get_api_version`).
    pub fn version(&self) -> Result<i32, Rs2Error> {
        self.call(|e| unsafe { (self.rs2_get_api_version)(e) })
    }

    /// Runs one C call with an error out-parameter; a set error becomes an [`Rs2Error`] (and is
    /// freed).
    pub fn call<T>(&self, f: impl FnOnce(E) -> T) -> Result<T, Rs2Error> {
        let mut err: *mut RsError = null_mut();
        let out = f(&mut err);
        if err.is_null() {
            return Ok(out);
        }
        // SAFETY: `err` is the error librealsense just set; it is read and then freed once.
        let e = unsafe {
            let e = Rs2Error {
                function: text((self.rs2_get_failed_function)(err)),
                args: text((self.rs2_get_failed_args)(err)),
                message: text((self.rs2_get_error_message)(err)),
            };
            (self.rs2_free_error)(err);
            e
        };
        Err(e)
    }

    /// Like [`call`](Self::call) for a function returning a handle that must not be null.
    fn handle<T>(&self, name: &str, f: impl FnOnce(E) -> *mut T) -> Result<NonNull<T>, Rs2Error> {
        let p = self.call(f)?;
        NonNull::new(p).ok_or_else(|| Rs2Error {
            function: name.into(),
            args: String::new(),
            message: "returned null".into(),
        })
    }
}

/// Deletes a librealsense handle when dropped.
macro_rules! owned {
    ($name:ident, $raw:ty, $delete:ident) => {
        /// An owned librealsense handle.
        #[derive(Debug)]
        pub struct $name {
            api: Arc<Api>,
            ptr: NonNull<$raw>,
        }
        impl $name {
            /// The raw pointer, for calls.
            pub fn as_ptr(&self) -> *mut $raw {
                self.ptr.as_ptr()
            }
        }
        impl Drop for $name {
            fn drop(&mut self) {
                // SAFETY: the handle is owned and deleted once, with the library still loaded.
                unsafe { (self.api.$delete)(self.ptr.as_ptr()) }
            }
        }
    };
}
owned!(Context, RsContext, rs2_delete_context);
owned!(DeviceList, RsDeviceList, rs2_delete_device_list);
owned!(Device, RsDevice, rs2_delete_device);
owned!(Pipeline, RsPipeline, rs2_delete_pipeline);
owned!(
    PipelineProfile,
    RsPipelineProfile,
    rs2_delete_pipeline_profile
);
owned!(Config, RsConfig, rs2_delete_config);
owned!(Frame, RsFrame, rs2_release_frame);
owned!(
    ProcessingBlock,
    RsProcessingBlock,
    rs2_delete_processing_block
);
owned!(FrameQueue, RsFrameQueue, rs2_delete_frame_queue);

// SAFETY: librealsense's handles are thread-safe objects (its own wrappers move them between
// threads); the bridge uses each from one thread at a time.
unsafe impl Send for Pipeline {}
unsafe impl Send for Context {}
unsafe impl Send for Config {}
unsafe impl Send for PipelineProfile {}
unsafe impl Send for Frame {}
unsafe impl Send for ProcessingBlock {}
unsafe impl Send for FrameQueue {}

fn cstring(what: &str, s: &str) -> Result<CString, Rs2Error> {
    CString::new(s).map_err(|_| Rs2Error {
        function: what.into(),
        args: format!("{s:?}"),
        message: "contains a NUL byte".into(),
    })
}

impl Context {
    /// A context for the library's own API version.
    pub fn new(api: &Arc<Api>) -> Result<Self, Rs2Error> {
        let version = api.version()?;
        let ptr = api.handle("rs2_create_context", |e| unsafe {
            (api.rs2_create_context)(version, e)
        })?;
        Ok(Self {
            api: api.clone(),
            ptr,
        })
    }

    /// The connected devices: name, serial, firmware, product line.
    pub fn devices(&self) -> Result<Vec<DeviceInfo>, Rs2Error> {
        let api = &self.api;
        let list = DeviceList {
            api: api.clone(),
            ptr: api.handle("rs2_query_devices", |e| unsafe {
                (api.rs2_query_devices)(self.as_ptr(), e)
            })?,
        };
        let n = api.call(|e| unsafe { (api.rs2_get_device_count)(list.as_ptr(), e) })?;
        (0..n)
            .map(|i| {
                let dev = Device {
                    api: api.clone(),
                    ptr: api.handle("rs2_create_device", |e| unsafe {
                        (api.rs2_create_device)(list.as_ptr(), i, e)
                    })?,
                };
                Ok(DeviceInfo {
                    name: dev.info(INFO_NAME)?,
                    serial: dev.info(INFO_SERIAL_NUMBER)?,
                    firmware: dev.info(INFO_FIRMWARE_VERSION)?,
                    product_line: dev.info(INFO_PRODUCT_LINE)?,
                })
            })
            .collect()
    }
}

/// What `camera list` prints of a device.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct DeviceInfo {
    /// Friendly name ("Intel RealSense D455").
    pub name: String,
    /// Serial number.
    pub serial: String,
    /// Firmware version.
    pub firmware: String,
    /// Product line ("D400").
    pub product_line: String,
}

impl Device {
    /// A `rs2_camera_info` field, empty when the device does not report it.
    fn info(&self, field: c_int) -> Result<String, Rs2Error> {
        let api = &self.api;
        if api.call(|e| unsafe { (api.rs2_supports_device_info)(self.as_ptr(), field, e) })? == 0 {
            return Ok(String::new());
        }
        Ok(text(api.call(|e| unsafe {
            (api.rs2_get_device_info)(self.as_ptr(), field, e)
        })?))
    }
}

impl Config {
    /// An empty pipeline config.
    pub fn new(api: &Arc<Api>) -> Result<Self, Rs2Error> {
        Ok(Self {
            api: api.clone(),
            ptr: api.handle("rs2_create_config", |e| unsafe {
                (api.rs2_create_config)(e)
            })?,
        })
    }

    /// The depth stream, Z16 (0 for width, height or rate: any).
    pub fn enable_depth(&self, width: i32, height: i32, fps: i32) -> Result<(), Rs2Error> {
        let api = &self.api;
        api.call(|e| unsafe {
            (api.rs2_config_enable_stream)(
                self.as_ptr(),
                STREAM_DEPTH,
                -1,
                width,
                height,
                FORMAT_Z16,
                fps,
                e,
            )
        })
    }

    /// The device with this serial number.
    pub fn enable_device(&self, serial: &str) -> Result<(), Rs2Error> {
        let s = cstring("rs2_config_enable_device", serial)?;
        let api = &self.api;
        api.call(|e| unsafe { (api.rs2_config_enable_device)(self.as_ptr(), s.as_ptr(), e) })
    }

    /// Plays a recording instead of a device, once (no repeat).
    pub fn enable_file(&self, path: &Path) -> Result<(), Rs2Error> {
        let s = cstring(
            "rs2_config_enable_device_from_file_repeat_option",
            &path.to_string_lossy(),
        )?;
        let api = &self.api;
        api.call(|e| unsafe {
            (api.rs2_config_enable_device_from_file_repeat_option)(self.as_ptr(), s.as_ptr(), 0, e)
        })
    }

    /// Records what the pipeline streams to `path` (librealsense's recorder).
    pub fn record_to(&self, path: &Path) -> Result<(), Rs2Error> {
        let s = cstring("rs2_config_enable_record_to_file", &path.to_string_lossy())?;
        let api = &self.api;
        api.call(|e| unsafe {
            (api.rs2_config_enable_record_to_file)(self.as_ptr(), s.as_ptr(), e)
        })
    }
}

impl Pipeline {
    /// A pipeline of `ctx`.
    pub fn new(ctx: &Context) -> Result<Self, Rs2Error> {
        let api = &ctx.api;
        Ok(Self {
            api: api.clone(),
            ptr: api.handle("rs2_create_pipeline", |e| unsafe {
                (api.rs2_create_pipeline)(ctx.as_ptr(), e)
            })?,
        })
    }

    /// Starts streaming what `config` asks for.
    pub fn start(&self, config: &Config) -> Result<PipelineProfile, Rs2Error> {
        let api = &self.api;
        Ok(PipelineProfile {
            api: api.clone(),
            ptr: api.handle("rs2_pipeline_start_with_config", |e| unsafe {
                (api.rs2_pipeline_start_with_config)(self.as_ptr(), config.as_ptr(), e)
            })?,
        })
    }

    /// Stops streaming.
    pub fn stop(&self) -> Result<(), Rs2Error> {
        let api = &self.api;
        api.call(|e| unsafe { (api.rs2_pipeline_stop)(self.as_ptr(), e) })
    }

    /// The next frame set, or `None` after `timeout_ms`.
    pub fn try_wait(&self, timeout_ms: u32) -> Result<Option<Frame>, Rs2Error> {
        let api = &self.api;
        let mut out: *mut RsFrame = null_mut();
        let got = api.call(|e| unsafe {
            (api.rs2_pipeline_try_wait_for_frames)(self.as_ptr(), &mut out, timeout_ms, e)
        })?;
        Ok(if got != 0 {
            NonNull::new(out).map(|ptr| Frame {
                api: api.clone(),
                ptr,
            })
        } else {
            None
        })
    }
}

impl PipelineProfile {
    /// The device the pipeline streams from (a playback device for a recording).
    fn device(&self) -> Result<Device, Rs2Error> {
        let api = &self.api;
        Ok(Device {
            api: api.clone(),
            ptr: api.handle("rs2_pipeline_profile_get_device", |e| unsafe {
                (api.rs2_pipeline_profile_get_device)(self.as_ptr(), e)
            })?,
        })
    }

    /// True when the pipeline plays a recording; sets its pace (real time, or as fast as the
    /// frames are taken).
    pub fn set_playback_real_time(&self, real_time: bool) -> Result<bool, Rs2Error> {
        let api = &self.api;
        let dev = self.device()?;
        let playback = api.call(|e| unsafe {
            (api.rs2_is_device_extendable_to)(dev.as_ptr(), EXTENSION_PLAYBACK, e)
        })? != 0;
        if playback {
            api.call(|e| unsafe {
                (api.rs2_playback_device_set_real_time)(dev.as_ptr(), c_int::from(real_time), e)
            })?;
        }
        Ok(playback)
    }

    /// True when a recording has been played to its end.
    pub fn playback_ended(&self) -> Result<bool, Rs2Error> {
        let api = &self.api;
        let dev = self.device()?;
        Ok(api
            .call(|e| unsafe { (api.rs2_playback_device_get_current_status)(dev.as_ptr(), e) })?
            == PLAYBACK_STATUS_STOPPED)
    }
}

/// One depth frame's pixels and what they mean, borrowed from its [`Frame`].
#[derive(Debug, Clone, Copy)]
pub struct DepthView<'f> {
    /// Z16 pixels, `stride` apart per row.
    pub data: &'f [u16],
    /// Image width, px.
    pub width: usize,
    /// Image height, px.
    pub height: usize,
    /// Pixels per row in `data`.
    pub stride: usize,
    /// Metres per depth unit.
    pub units_m: f32,
    /// The stream's intrinsics.
    pub intrinsics: Intrinsics,
    /// The camera's frame counter.
    pub number: u64,
    /// The capture time, ms (the device's clock).
    pub timestamp_ms: f64,
}

impl Frame {
    /// The depth frame of a frame set (or the frame itself when it is one); `None` when the set
    /// holds none.
    pub fn depth(self) -> Result<Option<Frame>, Rs2Error> {
        let api = self.api.clone();
        let is = |f: &Frame, ext| {
            api.call(|e| unsafe { (api.rs2_is_frame_extendable_to)(f.as_ptr(), ext, e) })
                .map(|v| v != 0)
        };
        if is(&self, EXTENSION_DEPTH_FRAME)? {
            return Ok(Some(self));
        }
        if !is(&self, EXTENSION_COMPOSITE_FRAME)? {
            return Ok(None);
        }
        let n = api.call(|e| unsafe { (api.rs2_embedded_frames_count)(self.as_ptr(), e) })?;
        for i in 0..n {
            let f = Frame {
                api: api.clone(),
                ptr: api.handle("rs2_extract_frame", |e| unsafe {
                    (api.rs2_extract_frame)(self.as_ptr(), i, e)
                })?,
            };
            if is(&f, EXTENSION_DEPTH_FRAME)? {
                return Ok(Some(f));
            }
        }
        Ok(None)
    }

    /// The depth pixels and their meaning (a depth frame, from [`depth`](Self::depth)).
    pub fn view(&self) -> Result<DepthView<'_>, Rs2Error> {
        let api = &self.api;
        let f = self.as_ptr();
        let bad = |message: String| Rs2Error {
            function: "rs2_get_frame_data".into(),
            args: String::new(),
            message,
        };
        let (width, height, stride_b, bpp) = (
            api.call(|e| unsafe { (api.rs2_get_frame_width)(f, e) })?,
            api.call(|e| unsafe { (api.rs2_get_frame_height)(f, e) })?,
            api.call(|e| unsafe { (api.rs2_get_frame_stride_in_bytes)(f, e) })?,
            api.call(|e| unsafe { (api.rs2_get_frame_bits_per_pixel)(f, e) })?,
        );
        if bpp != 16 || width <= 0 || height <= 0 || stride_b < 2 * width || stride_b % 2 != 0 {
            return Err(bad(format!(
                "not a Z16 depth frame: {width}x{height}, {bpp} bits per pixel, stride {stride_b} B"
            )));
        }
        let data = api.call(|e| unsafe { (api.rs2_get_frame_data)(f, e) })?;
        if data.is_null() || !(data as usize).is_multiple_of(2) {
            return Err(bad("no pixel data".into()));
        }
        let (w, h, stride) = (width as usize, height as usize, stride_b as usize / 2);
        // SAFETY: librealsense's frame holds `height` rows of `stride_b` bytes at `data`
        // (aligned for u16, checked), alive until the frame is released, which the borrow of
        // `self` outlives.
        let data = unsafe { std::slice::from_raw_parts(data.cast::<u16>(), stride * h) };
        let profile = api.call(|e| unsafe { (api.rs2_get_frame_stream_profile)(f, e) })?;
        let mut intrinsics = Intrinsics::default();
        api.call(|e| unsafe {
            (api.rs2_get_video_stream_intrinsics)(profile, &mut intrinsics, e)
        })?;
        Ok(DepthView {
            data,
            width: w,
            height: h,
            stride,
            units_m: api.call(|e| unsafe { (api.rs2_depth_frame_get_units)(f, e) })?,
            intrinsics,
            number: api.call(|e| unsafe { (api.rs2_get_frame_number)(f, e) })?,
            timestamp_ms: api.call(|e| unsafe { (api.rs2_get_frame_timestamp)(f, e) })?,
        })
    }
}

/// librealsense's own deprojection of pixel (u, v) at depth 1: the ray a depth scales, in the
/// camera's optical frame (its distortion model included).
pub fn deproject_ray(api: &Api, intrinsics: &Intrinsics, u: f32, v: f32) -> [f32; 3] {
    let mut point = [0.0f32; 3];
    let pixel = [u, v];
    // SAFETY: `point` has room for 3 floats and `pixel` holds 2, as rsutil.h declares.
    unsafe {
        (api.rs2_deproject_pixel_to_point)(point.as_mut_ptr(), intrinsics, pixel.as_ptr(), 1.0)
    };
    point
}

/// One of librealsense's post-processing filters, with its own output queue.
#[derive(Debug)]
pub struct Filter {
    name: &'static str,
    block: ProcessingBlock,
    queue: FrameQueue,
}

impl Filter {
    /// `rs2_create_<name>_filter_block`, with `options` set (`rs2_option`, value).
    pub fn new(
        api: &Arc<Api>,
        name: &'static str,
        options: &[(c_int, f32)],
    ) -> Result<Self, Rs2Error> {
        let create = match name {
            "decimation" => api.rs2_create_decimation_filter_block,
            "spatial" => api.rs2_create_spatial_filter_block,
            "temporal" => api.rs2_create_temporal_filter_block,
            _ => api.rs2_create_hole_filling_filter_block,
        };
        let block = ProcessingBlock {
            api: api.clone(),
            ptr: api.handle(name, |e| unsafe { create(e) })?,
        };
        for &(option, value) in options {
            api.call(|e| unsafe {
                (api.rs2_set_option)(block.as_ptr().cast::<RsOptions>(), option, value, e)
            })?;
        }
        let queue = FrameQueue {
            api: api.clone(),
            ptr: api.handle("rs2_create_frame_queue", |e| unsafe {
                (api.rs2_create_frame_queue)(1, e)
            })?,
        };
        api.call(|e| unsafe {
            (api.rs2_start_processing_queue)(block.as_ptr(), queue.as_ptr(), e)
        })?;
        Ok(Self { name, block, queue })
    }

    /// The filter's name.
    pub fn name(&self) -> &'static str {
        self.name
    }

    /// Filters `frame` (taken) and returns the result.
    pub fn apply(&self, frame: Frame) -> Result<Frame, Rs2Error> {
        let api = frame.api.clone();
        let raw = frame.as_ptr();
        std::mem::forget(frame); // rs2_process_frame takes the reference
        api.call(|e| unsafe { (api.rs2_process_frame)(self.block.as_ptr(), raw, e) })?;
        let mut out: *mut RsFrame = null_mut();
        let got = api.call(|e| unsafe {
            (api.rs2_try_wait_for_frame)(self.queue.as_ptr(), 1000, &mut out, e)
        })?;
        match NonNull::new(out) {
            Some(ptr) if got != 0 => Ok(Frame { api, ptr }),
            _ => Err(Rs2Error {
                function: "rs2_try_wait_for_frame".into(),
                args: self.name.into(),
                message: "the filter gave no frame within 1 s".into(),
            }),
        }
    }
}
