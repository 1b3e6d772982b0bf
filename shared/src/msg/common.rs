//! Types every message uses: frames, poses, bounded text and the names of the processes.

use crate::wire::WireLayout;
use iceoryx2::prelude::ZeroCopySend;

/// A named coordinate frame (REP-105 style). All frames are right-handed, z up, metres.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend, WireLayout, serde::Serialize)]
pub enum FrameId {
    /// The cell's fixed frame: origin on the table under the jig centre, z up.
    World,
    /// The jig: origin at the centre of the rigid ring's top plane, z up.
    Jig,
    /// C_f, the cavity frame at the stamp's apex (the paper's Fig. 1c).
    Cavity,
    /// The robot's tool centre point, between the gripper fingertips.
    Tcp,
    /// The depth camera's optical frame (z forward, x right, y down).
    Camera,
    /// The part's own frame (its mesh origin).
    Part,
}

/// A rigid pose: where `frame`'s child sits, expressed in `frame`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, WireLayout, serde::Serialize)]
pub struct Pose {
    /// The frame the pose is expressed in.
    pub frame: FrameId,
    /// Position in metres.
    pub position_m: [f64; 3],
    /// Orientation as a unit quaternion, scalar first (w, x, y, z).
    pub orientation_wxyz: [f64; 4],
}

impl Pose {
    /// The identity pose in `frame`.
    pub const fn identity(frame: FrameId) -> Self {
        Self {
            frame,
            position_m: [0.0; 3],
            orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
        }
    }

    /// True when every number is finite and the quaternion has unit norm (within 1e-6), i.e. the
    /// pose can be used without normalising or guessing.
    pub fn is_valid(&self) -> bool {
        let finite = self
            .position_m
            .iter()
            .chain(self.orientation_wxyz.iter())
            .all(|v| v.is_finite());
        let norm2: f64 = self.orientation_wxyz.iter().map(|q| q * q).sum();
        finite && (norm2 - 1.0).abs() < 2e-6
    }
}

/// Bounded UTF-8 text that lives inside a message: `len` bytes of `bytes` are valid.
#[repr(C)]
#[derive(Clone, Copy, PartialEq, Eq, ZeroCopySend)]
pub struct Text<const N: usize> {
    len: u32,
    bytes: [u8; N],
}

/// As the string it holds (`topics echo`, the JSON of a message).
impl<const N: usize> serde::Serialize for Text<N> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.as_str())
    }
}

impl<const N: usize> Text<N> {
    /// Empty text.
    pub const fn empty() -> Self {
        Self {
            len: 0,
            bytes: [0; N],
        }
    }

    /// Copies `s`, truncated to at most `N` bytes at a character boundary (never splits a char).
    pub fn new(s: &str) -> Self {
        let mut end = s.len().min(N);
        while !s.is_char_boundary(end) {
            end -= 1;
        }
        let mut bytes = [0; N];
        bytes[..end].copy_from_slice(&s.as_bytes()[..end]);
        Self {
            len: end as u32,
            bytes,
        }
    }

    /// The text; a corrupt length or invalid UTF-8 from a misbehaving peer reads as the valid prefix.
    pub fn as_str(&self) -> &str {
        let len = (self.len as usize).min(N);
        match core::str::from_utf8(&self.bytes[..len]) {
            Ok(s) => s,
            Err(e) => core::str::from_utf8(&self.bytes[..e.valid_up_to()]).unwrap_or_default(),
        }
    }

    /// True when there is no text.
    pub fn is_empty(&self) -> bool {
        self.as_str().is_empty()
    }
}

impl<const N: usize> WireLayout for Text<N> {
    fn wire_type() -> crate::wire::WireType {
        crate::wire::WireType::Text {
            capacity: N,
            size: core::mem::size_of::<Self>(),
        }
    }
}

impl<const N: usize> Default for Text<N> {
    fn default() -> Self {
        Self::empty()
    }
}

impl<const N: usize> core::fmt::Debug for Text<N> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{:?}", self.as_str())
    }
}

impl<const N: usize> core::fmt::Display for Text<N> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A reason or diagnostic carried in a message.
pub type Reason = Text<120>;
/// A part's catalog id (e.g. `a`, `sprocket`, or a user part's file stem).
pub type PartId = Text<32>;

/// The processes of a cell. Their names are the iceoryx2 node names and the binary names.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    ZeroCopySend,
    WireLayout,
    serde::Serialize,
)]
pub enum ServiceId {
    /// Plans the cavity depth D*, the SPP/DDP and the regrasp.
    Planner,
    /// Turns motion commands into the 1 kHz robot setpoint stream.
    Trajgen,
    /// Drives the jig's pneumatics over Modbus TCP.
    Vacuum,
    /// Grades the cavity and the placement from depth-camera clouds.
    Grader,
    /// The cell's state machine.
    Supervisor,
    /// The digital twin of the cell's hardware (sim topology only).
    Simcell,
    /// The robot bridge: trajgen's setpoints to the arm's controller, its state and safety
    /// stops back.
    Robot,
    /// The camera bridge: a RealSense depth camera's frames (live or a recording) as clouds.
    Camera,
    /// The bag recorder (optional in every topology): every topic into an MCAP file.
    Recorder,
    /// `cargo xtask sim|cell`: starts, watches and stops the others.
    Launcher,
    /// `cargo xtask topics|nodes`: a read-only look into a running instance (never part of a
    /// topology).
    Inspector,
    /// The link of one host of a topology over several: the `[link]` topics relayed to the
    /// other hosts through iceoryx2's zenoh tunnel. Last, so that the wire values of the others
    /// (in the bags already recorded) stay as they were.
    Link,
}

impl ServiceId {
    /// Every process that can appear in a topology, in the order a cell starts them.
    pub const ALL: [ServiceId; 11] = [
        ServiceId::Recorder,
        ServiceId::Link,
        ServiceId::Simcell,
        ServiceId::Vacuum,
        ServiceId::Robot,
        ServiceId::Camera,
        ServiceId::Trajgen,
        ServiceId::Planner,
        ServiceId::Grader,
        ServiceId::Supervisor,
        ServiceId::Launcher,
    ];

    /// The process's name: its binary, its iceoryx2 node and its log target.
    pub const fn name(self) -> &'static str {
        match self {
            ServiceId::Planner => "planner",
            ServiceId::Trajgen => "trajgen",
            ServiceId::Vacuum => "vacuum",
            ServiceId::Grader => "grader",
            ServiceId::Supervisor => "supervisor",
            ServiceId::Simcell => "simcell",
            ServiceId::Robot => "robot",
            ServiceId::Camera => "camera",
            ServiceId::Recorder => "recorder",
            ServiceId::Launcher => "launcher",
            ServiceId::Inspector => "inspect",
            ServiceId::Link => "link",
        }
    }

    /// Looks a process up by its name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.name() == name)
    }
}

impl core::fmt::Display for ServiceId {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_truncates_at_a_char_boundary() {
        let t = Text::<4>::new("aé€");
        assert_eq!(t.as_str(), "aé");
        assert_eq!(Text::<8>::new("grader").as_str(), "grader");
        assert!(Text::<8>::empty().is_empty());
    }

    #[test]
    fn pose_validity_checks_finiteness_and_unit_norm() {
        assert!(Pose::identity(FrameId::World).is_valid());
        let mut p = Pose::identity(FrameId::Jig);
        p.orientation_wxyz = [0.9, 0.0, 0.0, 0.0];
        assert!(!p.is_valid());
        p.orientation_wxyz = [1.0, 0.0, 0.0, 0.0];
        p.position_m[2] = f64::NAN;
        assert!(!p.is_valid());
    }

    #[test]
    fn service_names_round_trip() {
        for s in ServiceId::ALL {
            assert_eq!(ServiceId::from_name(s.name()), Some(s));
        }
        assert_eq!(ServiceId::from_name("nope"), None);
    }
}
