//! The one table of topics.
//!
//! Every iceoryx2 service of the cell is declared here, once: its name, payload, user header,
//! producers, consumers and QoS. Each topic is a zero-sized marker type implementing [`Topic`];
//! [`ipc`](crate::ipc) opens ports only from these markers, so no service name or payload type is
//! spelled twice. Each topic has a paired event service (`<name>/event`) that its publishers
//! notify after every send, so consumers wait on it with a `WaitSet` instead of polling.
//!
//! The table is data: this module names no iceoryx2 port or node. The IPC layer reads it (one
//! way: `ipc` uses `topics`, never the reverse).
//!
//! The recorder (`cargo xtask sim --bag`) subscribes every topic; it is not listed among the
//! consumers.
//!
//! [`TOPICS`] lists them for people: ARCHITECTURE.md embeds [`markdown_table`] and a test fails
//! when the two differ (`cargo xtask topics` prints the current table).

use crate::ServiceId::{self, *};
use crate::msg::*;
use iceoryx2::prelude::{IceoryxSend, ZeroCopySend};

/// What a full subscriber buffer does to the next sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Overflow {
    /// The oldest unread sample is overwritten (state streams: the newest value matters).
    DropOldest,
    /// The publisher retries until the subscriber has room (commands: none may be lost).
    Block,
}

/// The quality of service of one topic. Every opener uses the same values, so the first
/// process to create the service and every later one agree.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Samples a late subscriber receives on connecting.
    pub history: usize,
    /// Unread samples a subscriber can hold.
    pub buffer: usize,
    /// Publishers allowed at once.
    pub max_publishers: usize,
    /// Subscribers allowed at once (consumers, the launcher, monitors, tests).
    pub max_subscribers: usize,
    /// What a full buffer does.
    pub overflow: Overflow,
    /// For slice topics: the most elements one sample may hold; 0 for fixed-size payloads.
    pub max_slice_len: usize,
}

/// The room the recorder's subscriber has on a stream topic, samples: it takes the streams every
/// few ms, and on a loaded host may be off the CPU for longer than a consumer's buffer lasts
/// (16 samples are 16 ms of the 1 kHz setpoints); 256 are a quarter of a second of them.
pub const RECORDER_BUFFER: usize = 256;

impl Qos {
    /// A state stream: fixed-size samples that drop their oldest, with room for a burst. The
    /// recorder takes these on a timer instead of a wake-up per sample.
    pub const fn is_stream(&self) -> bool {
        matches!(self.overflow, Overflow::DropOldest)
            && self.buffer >= 16
            && self.max_slice_len == 0
    }

    /// The largest buffer a subscriber may ask for: the consumers' [`buffer`](Self::buffer), and
    /// [`RECORDER_BUFFER`] for the recorder on a stream (the slack costs shared memory only on the
    /// small fixed-size streams, never on clouds).
    pub const fn max_buffer(&self) -> usize {
        if self.is_stream() && RECORDER_BUFFER > self.buffer {
            RECORDER_BUFFER
        } else {
            self.buffer
        }
    }
}

/// A topic's row in the table.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TopicInfo {
    /// The marker type's name (`Heartbeats`).
    pub marker: &'static str,
    /// The iceoryx2 service name.
    pub name: &'static str,
    /// The paired event service's name.
    pub event: &'static str,
    /// The payload type as written in Rust.
    pub payload: &'static str,
    /// The user header type (`()` for none).
    pub header: &'static str,
    /// Who publishes. `simcell` stands for the camera (the twin in sim; the camera bridge is
    /// to come); the arm's side is the robot bridge in sim and cell alike.
    pub producers: &'static [ServiceId],
    /// Who subscribes.
    pub consumers: &'static [ServiceId],
    /// QoS.
    pub qos: Qos,
    /// `None`: the topic may cross to another host, when a topology's `[link]` lists it;
    /// `Some(why)`: it must stay on one host (a topology that splits its ends is refused).
    pub local_only: Option<&'static str>,
}

/// A topic of the cell: implemented only by the marker types of [`TOPICS`].
pub trait Topic: 'static {
    /// The payload: a fixed-size message, or `[T]` for a slice topic.
    type Payload: core::fmt::Debug + IceoryxSend + serde::Serialize + ?Sized + 'static;
    /// The user header (`()` for none).
    type Header: core::fmt::Debug + ZeroCopySend + Default + serde::Serialize + 'static;
    /// The row of the table.
    const INFO: TopicInfo;
}

macro_rules! topics {
    ($(
        $(#[doc = $doc:literal])*
        $marker:ident: $name:literal => $payload:ty, header $header:ty,
            from [$($producer:ident),*] to [$($consumer:ident),*],
            history $history:literal, buffer $buffer:literal,
            publishers $pubs:literal, subscribers $subs:literal, $overflow:ident
            $(, slice $slice:expr)? $(, local $why:literal)?;
    )*) => {
        $(
            $(#[doc = $doc])*
            #[derive(Debug, Clone, Copy)]
            pub struct $marker;

            impl Topic for $marker {
                type Payload = $payload;
                type Header = $header;
                const INFO: TopicInfo = TopicInfo {
                    marker: stringify!($marker),
                    name: $name,
                    event: concat!($name, "/event"),
                    payload: stringify!($payload),
                    header: stringify!($header),
                    producers: &[$($producer),*],
                    consumers: &[$($consumer),*],
                    qos: Qos {
                        history: $history,
                        buffer: $buffer,
                        max_publishers: $pubs,
                        max_subscribers: $subs,
                        overflow: Overflow::$overflow,
                        max_slice_len: 0 $(+ $slice)?,
                    },
                    local_only: local_only(&[$($why)?]),
                };
            }
        )*

        /// Every topic of the cell, in the order of the table.
        pub const TOPICS: &[TopicInfo] = &[$(<$marker as Topic>::INFO),*];

        /// Calls `v` with the type of every fixed-size topic, in the order of the table (the
        /// slice topic, [`Clouds`], is not visited).
        pub fn visit_fixed(v: &mut impl FixedTopicVisitor) {
            $( visit_one!(v, $marker $(, $slice)?); )*
        }
    };
}

/// The macro's optional `local "why"`, as [`TopicInfo::local_only`].
const fn local_only(why: &[&'static str]) -> Option<&'static str> {
    match why {
        [w] => Some(w),
        _ => None,
    }
}

macro_rules! visit_one {
    ($v:ident, $marker:ident) => {
        $v.visit::<$marker>()
    };
    ($v:ident, $marker:ident, $slice:expr) => {};
}

/// Work done with the types of each fixed-size topic ([`visit_fixed`]): what the inspector
/// (`cargo xtask topics list|echo|hz`) needs to open a topic named at run time.
pub trait FixedTopicVisitor {
    /// Called once per fixed-size topic.
    fn visit<T: Topic>(&mut self)
    where
        T::Payload: Sized + Copy + ZeroCopySend + crate::wire::WireLayout;
}

topics! {
    /// Liveness of every process; readiness for the launcher, deadlines for the supervisor.
    Heartbeats: "softjig/heartbeat" => Heartbeat, header (),
        from [Planner, Trajgen, Vacuum, Grader, Supervisor, Simcell, Robot, Camera, Recorder, Link] to [Supervisor, Launcher],
        history 0, buffer 64, publishers 10, subscribers 6, DropOldest;
    /// "Report your status": one request, answered by every process.
    StatusRequests: "softjig/status/request" => StatusRequest, header (),
        from [Supervisor, Launcher] to [Planner, Trajgen, Vacuum, Grader, Supervisor, Simcell, Robot, Camera, Recorder, Link],
        history 0, buffer 8, publishers 4, subscribers 10, DropOldest;
    /// The answers to [`StatusRequests`].
    StatusReports: "softjig/status/report" => StatusReport, header (),
        from [Planner, Trajgen, Vacuum, Grader, Supervisor, Simcell, Robot, Camera, Recorder, Link] to [Supervisor, Launcher],
        history 0, buffer 32, publishers 10, subscribers 6, DropOldest;
    /// The supervisor asks for a cavity plan.
    PlanRequests: "softjig/plan/request" => PlanRequest, header (),
        from [Supervisor] to [Planner],
        history 0, buffer 8, publishers 2, subscribers 4, Block;
    /// The planner's answers; a late subscriber gets the last one.
    Plans: "softjig/plan" => CavityPlan, header (),
        from [Planner] to [Supervisor, Grader, Simcell],
        history 1, buffer 8, publishers 2, subscribers 6, DropOldest;
    /// Motion commands for the trajectory generator.
    MotionCommands: "softjig/motion/command" => MotionCommand, header (),
        from [Supervisor] to [Trajgen],
        history 0, buffer 16, publishers 2, subscribers 4, Block;
    /// Progress of the current motion, at the status rate.
    MotionStatuses: "softjig/motion/status" => MotionStatus, header (),
        from [Trajgen] to [Supervisor],
        history 1, buffer 16, publishers 2, subscribers 6, DropOldest;
    /// The 1 kHz TCP setpoint stream for the robot.
    RobotSetpoints: "softjig/robot/setpoint" => RobotSetpoint, header (),
        from [Trajgen] to [Robot],
        history 0, buffer 16, publishers 2, subscribers 4, DropOldest,
        local "the 1 kHz setpoint stream: a network's jitter would be the arm's";
    /// The robot's measured TCP and gripper state, from the arm's controller (the twin's in sim).
    RobotStates: "softjig/robot/state" => RobotState, header (),
        from [Robot] to [Trajgen, Supervisor],
        history 1, buffer 16, publishers 2, subscribers 6, DropOldest;
    /// Commands for the jig's pneumatics.
    VacuumCommands: "softjig/vacuum/command" => VacuumCommand, header (),
        from [Supervisor] to [Vacuum],
        history 0, buffer 8, publishers 2, subscribers 4, Block;
    /// The jig's pressure, valves, phase and faults, at a fixed rate.
    VacuumStates: "softjig/vacuum/state" => VacuumState, header (),
        from [Vacuum] to [Supervisor],
        history 1, buffer 16, publishers 2, subscribers 6, DropOldest;
    /// Depth-camera point clouds, zero-copy and organized (one point per pixel, row-major, NaN
    /// where the pixel has no depth): up to one full 848x480 frame per sample, written in place.
    Clouds: "softjig/camera/cloud" => [CloudPoint], header CloudHeader,
        from [Simcell, Camera] to [Grader],
        history 0, buffer 2, publishers 2, subscribers 4, DropOldest, slice MAX_CLOUD_POINTS;
    /// "Grade the next frame against this plan".
    GradeRequests: "softjig/grade/request" => GradeRequest, header (),
        from [Supervisor] to [Grader],
        history 0, buffer 8, publishers 2, subscribers 4, Block;
    /// Cavity grades (RANSAC + ICP residual).
    CavityGrades: "softjig/grade/cavity" => CavityGrade, header (),
        from [Grader] to [Supervisor],
        history 1, buffer 8, publishers 2, subscribers 6, DropOldest;
    /// Placement grades (estimated pose against the SPP).
    PlacementGrades: "softjig/grade/placement" => PlacementGrade, header (),
        from [Grader] to [Supervisor],
        history 1, buffer 8, publishers 2, subscribers 6, DropOldest;
    /// Calibration sightings (the stamp or the jig, camera frame).
    Sightings: "softjig/grade/sighting" => Sighting, header (),
        from [Grader] to [Supervisor, Simcell],
        history 1, buffer 8, publishers 2, subscribers 6, DropOldest;
    /// The supervisor's state on every transition.
    SupervisorStates: "softjig/supervisor/state" => SupervisorState, header (),
        from [Supervisor] to [Launcher, Simcell],
        history 1, buffer 32, publishers 2, subscribers 6, DropOldest;
    /// Emergency stops: the robot bridge's (the arm's safety stops, its program stopped, its
    /// connection lost; in sim, the twin's controller's).
    EStops: "softjig/safety/estop" => EStop, header (),
        from [Robot] to [Supervisor, Trajgen],
        history 1, buffer 8, publishers 4, subscribers 6, Block;
}

fn names(list: &[ServiceId]) -> String {
    list.iter().map(|s| s.name()).collect::<Vec<_>>().join(", ")
}

/// The table as Markdown, as embedded in ARCHITECTURE.md.
pub fn markdown_table() -> String {
    let mut out = String::from(
        "| topic (iceoryx2 service) | payload | header | producers | consumers | history | buffer | max pub/sub | overflow | crosses hosts |\n\
         |---|---|---|---|---|---|---|---|---|---|\n",
    );
    for t in TOPICS {
        let q = &t.qos;
        let payload = if q.max_slice_len > 0 {
            format!("`{}` (≤ {})", t.payload, q.max_slice_len)
        } else {
            format!("`{}`", t.payload)
        };
        out.push_str(&format!(
            "| `{}` | {} | `{}` | {} | {} | {} | {} | {}/{} | {:?} | {} |\n",
            t.name,
            payload,
            t.header,
            names(t.producers),
            names(t.consumers),
            q.history,
            q.buffer,
            q.max_publishers,
            q.max_subscribers,
            q.overflow,
            t.local_only
                .map_or("when linked".to_owned(), |why| format!("no: {why}")),
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_and_every_topic_has_both_ends() {
        for (i, t) in TOPICS.iter().enumerate() {
            assert!(
                !TOPICS[..i]
                    .iter()
                    .any(|u| u.name == t.name || u.marker == t.marker),
                "{} is declared twice",
                t.name
            );
            assert!(
                !t.producers.is_empty() && !t.consumers.is_empty(),
                "{}",
                t.name
            );
            assert!(t.qos.buffer > 0 && t.qos.max_publishers >= t.producers.len().min(2));
            assert!(t.name.starts_with("softjig/"));
        }
    }

    #[test]
    fn only_the_setpoint_stream_must_stay_on_one_host() {
        let local: Vec<_> = TOPICS.iter().filter(|t| t.local_only.is_some()).collect();
        assert_eq!(local.len(), 1);
        assert_eq!(local[0].name, RobotSetpoints::INFO.name);
    }

    #[test]
    fn only_the_cloud_is_a_slice_topic_and_it_holds_a_full_frame() {
        let slices: Vec<_> = TOPICS.iter().filter(|t| t.qos.max_slice_len > 0).collect();
        assert_eq!(slices.len(), 1);
        assert_eq!(slices[0].name, Clouds::INFO.name);
        assert_eq!(Clouds::INFO.qos.max_slice_len, 848 * 480);
    }
}
