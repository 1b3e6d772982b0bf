//! The bag's settings shared by the recorder and the launcher (`cargo xtask sim --bag-clouds`,
//! `cargo xtask replay --only --speed`), which checks them before any process starts, and a
//! bag read back ([`BagMessage`]; with the `mcap` feature, [`load`] and [`for_each_message`]):
//! what the recorder's replay and the supervisor's re-simulation both read. The bag's format
//! is in [`crate::wire`].

use crate::msg::ServiceId;
use crate::topics::{Clouds, FixedTopicVisitor, Topic, visit_fixed};
use crate::wire::{self, WireLayout, WireType};
use iceoryx2::prelude::ZeroCopySend;
use std::str::FromStr;

/// Which point clouds a bag keeps. A full frame is 4.9 MB: 30 Hz of them is 147 MB/s before
/// compression.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CloudPolicy {
    /// Every cloud that arrives while a grade request is unanswered (the frame the grader used
    /// is among them), and at least one a second.
    Graded,
    /// Every cloud.
    All,
    /// No cloud.
    Off,
    /// At most this many a second, Hz.
    Rate(f64),
}

impl FromStr for CloudPolicy {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "graded" => Ok(Self::Graded),
            "all" => Ok(Self::All),
            "off" => Ok(Self::Off),
            _ => {
                let hz = s.strip_suffix("_hz").unwrap_or(s);
                match hz.parse::<f64>() {
                    Ok(v) if v.is_finite() && v > 0.0 => Ok(Self::Rate(v)),
                    _ => Err(format!(
                        "--clouds {s:?}: expected graded, all, off or a rate in Hz (5, 5_hz)"
                    )),
                }
            }
        }
    }
}

impl std::fmt::Display for CloudPolicy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Graded => f.write_str("graded"),
            Self::All => f.write_str("all"),
            Self::Off => f.write_str("off"),
            Self::Rate(hz) => write!(f, "{hz}_hz"),
        }
    }
}

/// The services a replay can run: the grader and the planner live (every answer names its
/// request); the supervisor (`supervisor --mode replay`), the trajectory generator (`trajgen
/// replay`) and the vacuum driver (`vacuum replay`) re-simulated from the bag, without IPC.
pub const REPLAYABLE: [ServiceId; 5] = [
    ServiceId::Grader,
    ServiceId::Planner,
    ServiceId::Supervisor,
    ServiceId::Trajgen,
    ServiceId::Vacuum,
];

/// The replayable services that run live beside the player (the rest are re-simulated).
pub const LIVE: [ServiceId; 2] = [ServiceId::Grader, ServiceId::Planner];

/// How fast a replay feeds the services.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Speed {
    /// Recorded time divided by this factor (1 = as recorded).
    Factor(f64),
    /// As fast as the services answer (lock-step).
    Max,
}

impl FromStr for Speed {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s == "max" {
            return Ok(Self::Max);
        }
        match s.parse::<f64>() {
            Ok(f) if f.is_finite() && f > 0.0 => Ok(Self::Factor(f)),
            _ => Err(format!(
                "--speed {s:?}: expected max or a factor above 0 (1 = as recorded)"
            )),
        }
    }
}

/// Parses `--only grader,planner,supervisor`: the services of [`REPLAYABLE`].
pub fn parse_only(s: &str) -> Result<Vec<ServiceId>, String> {
    parse_among(s, &REPLAYABLE, "cannot be replayed (replayable")
}

/// Parses the player's `--only grader,planner`: the services of [`LIVE`].
pub fn parse_live(s: &str) -> Result<Vec<ServiceId>, String> {
    parse_among(s, &LIVE, "does not run live beside the player (live")
}

fn parse_among(s: &str, allowed: &[ServiceId], refusal: &str) -> Result<Vec<ServiceId>, String> {
    let mut out = Vec::new();
    for name in s.split(',').map(str::trim) {
        let id = ServiceId::from_name(name)
            .filter(|id| allowed.contains(id))
            .ok_or_else(|| {
                let names: Vec<&str> = allowed.iter().map(|s| s.name()).collect();
                format!("--only {s:?}: {name:?} {refusal}: {})", names.join(", "))
            })?;
        if !out.contains(&id) {
            out.push(id);
        }
    }
    Ok(out)
}

/// One message read back.
#[derive(Debug, Clone)]
pub struct BagMessage {
    /// Its channel's topic.
    pub topic: String,
    /// Its log time, ns.
    pub log_ns: u64,
    /// Its publish time, ns.
    pub publish_ns: u64,
    /// Its bytes.
    pub data: Vec<u8>,
}

impl BagMessage {
    /// `value` as a bag holds it on `topic`, logged and published at `log_ns` (a tape for the
    /// re-simulations' tests).
    pub fn of<T: WireLayout>(topic: &str, log_ns: u64, value: &T) -> Self {
        let mut data = Vec::new();
        wire::encode_into(value, &mut data);
        Self {
            topic: topic.into(),
            log_ns,
            publish_ns: log_ns,
            data,
        }
    }

    /// Its value as `T`, checked ([`wire::read`]); the error names the topic and the log time.
    pub fn value<T: WireLayout + Copy>(&self) -> Result<T, String> {
        wire::read(&self.data)
            .map_err(|e| format!("{} at log time {} ns: {e}", self.topic, self.log_ns))
    }
}

/// A message's bytes on `topic` as JSON by this build's layout, without the top-level fields
/// named in `left_out` (stamps, loop counts: what a re-simulation does not reproduce).
pub fn decoded(topic: &str, data: &[u8], left_out: &[&str]) -> Result<serde_json::Value, String> {
    let layout = layout_of(topic).ok_or_else(|| format!("{topic}: not a topic of this build"))?;
    let mut v = wire::decode(&layout, data).map_err(|e| format!("{topic}: {e}"))?;
    if let Some(o) = v.as_object_mut() {
        for f in left_out {
            o.remove(*f);
        }
    }
    Ok(v)
}

/// A re-simulation (`supervisor --mode replay`, `trajgen replay`, `vacuum replay`) run by
/// `resimulate` over the cell config that `common` names and the messages of the bag at `path`
/// on the topics `wanted` says. A bag that was not finished is said on stderr, under `who`'s
/// name, and re-simulated as far as it goes; a bag or config it cannot start from is said and
/// is the exit code 2.
#[cfg(feature = "mcap")]
pub fn resimulated<C>(
    common: &crate::service::CommonArgs,
    path: &std::path::Path,
    wanted: impl Fn(&str) -> bool,
    who: &str,
    resimulate: impl FnOnce(&crate::config::CellConfig, &[BagMessage]) -> Result<C, String>,
) -> Result<C, std::process::ExitCode> {
    let fail = |e: String| crate::service::fail(&e, false, 2);
    let (_, cell) = common.load_configs().map_err(|e| fail(e.to_string()))?;
    let (msgs, truncated) = load(path, wanted).map_err(fail)?;
    if let Some(why) = truncated {
        eprintln!(
            "{who}: {}: not finished ({why}); re-simulating what it holds",
            path.display()
        );
    }
    resimulate(&cell, &msgs).map_err(|e| fail(format!("{}: {e}", path.display())))
}

/// A re-simulation's end: its comparison written to `report` as JSON, and the exit code: 0
/// when there is no difference, 1 when there are `differences` (or the report cannot be
/// written).
pub fn resimulation_exit(
    who: &str,
    report: Option<&std::path::Path>,
    comparison: &impl serde::Serialize,
    differences: usize,
) -> std::process::ExitCode {
    if let Some(path) = report {
        let text = serde_json::to_string_pretty(comparison).unwrap_or_default();
        if let Err(e) = std::fs::write(path, text + "\n") {
            return crate::service::fail(&format!("{}: {e}", path.display()), false, 1);
        }
    }
    if differences == 0 {
        std::process::ExitCode::SUCCESS
    } else {
        println!("[{who}] the re-simulation differs from the bag in {differences} messages");
        std::process::ExitCode::from(1)
    }
}

/// The layout of a topic by name: what a channel of this build's bags has as its schema.
pub fn layout_of(name: &str) -> Option<WireType> {
    struct Find<'a>(&'a str, Option<WireType>);
    impl FixedTopicVisitor for Find<'_> {
        fn visit<T: Topic>(&mut self)
        where
            T::Payload: Sized + Copy + ZeroCopySend + WireLayout,
        {
            if T::INFO.name == self.0 {
                self.1 = Some(T::Payload::wire_type());
            }
        }
    }
    if name == Clouds::INFO.name {
        return Some(wire::cloud_layout());
    }
    let mut f = Find(name, None);
    visit_fixed(&mut f);
    f.1
}

/// The leaves where two decoded messages differ, appended to `out` as `path: old → new`
/// (`path` is where `a` and `b` sit; `""` at the top).
pub fn diff(path: &str, a: &serde_json::Value, b: &serde_json::Value, out: &mut Vec<String>) {
    use serde_json::Value;
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            for (k, va) in x {
                let p = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                diff(&p, va, y.get(k).unwrap_or(&Value::Null), out);
            }
        }
        (Value::Array(x), Value::Array(y)) if x.len() == y.len() => {
            for (i, (va, vb)) in x.iter().zip(y).enumerate() {
                diff(&format!("{path}[{i}]"), va, vb, out);
            }
        }
        _ if a != b => out.push(format!("{path}: {a} → {b}")),
        _ => {}
    }
}

/// Reads every message of `path` in file order, calling `each` for each; stops at the end or
/// at a truncated tail, whose error is returned as `Ok(Some(why))`.
#[cfg(feature = "mcap")]
pub fn for_each_message(
    path: &std::path::Path,
    mut each: impl FnMut(&mcap::Message<'_>),
) -> Result<Option<String>, String> {
    use mcap::read::{MessageStream, Options};
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    if !bytes.starts_with(mcap::MAGIC) {
        return Err(format!(
            "{}: not an MCAP file (it does not start with the MCAP magic)",
            path.display()
        ));
    }
    let stream = MessageStream::new_with_options(&bytes, Options::IgnoreEndMagic.into())
        .map_err(|e| format!("{}: not an MCAP file: {e}", path.display()))?;
    for m in stream {
        match m {
            Ok(m) => each(&m),
            Err(e) => return Ok(Some(e.to_string())),
        }
    }
    // A complete file ends with its footer and magic.
    Ok((!bytes.ends_with(mcap::MAGIC)).then(|| "no footer: the recorder did not finish".into()))
}

/// The messages of the bag at `path` on the topics `wanted` says, in file order, and why it
/// ends early (a recorder killed mid-run) if it does. Each wanted topic must have this build's
/// layout as its schema: a bag recorded by another version is refused with the topic's name,
/// rather than its bytes read as today's types.
#[cfg(feature = "mcap")]
pub fn load(
    path: &std::path::Path,
    wanted: impl Fn(&str) -> bool,
) -> Result<(Vec<BagMessage>, Option<String>), String> {
    let mut out = Vec::new();
    let mut mismatch = None;
    let truncated = for_each_message(path, |m| {
        let topic = m.channel.topic.as_str();
        if !wanted(topic) {
            return;
        }
        if mismatch.is_none()
            && let Some(schema) = &m.channel.schema
            && layout_of(topic).map(|l| l.schema_json().into_bytes()) != Some(schema.data.to_vec())
        {
            mismatch = Some(format!(
                "{}: the bag's layout of {topic} is not this build's (recorded by another version)",
                path.display()
            ));
        }
        out.push(BagMessage {
            topic: topic.to_string(),
            log_ns: m.log_time,
            publish_ns: m.publish_time,
            data: m.data.to_vec(),
        });
    })?;
    match mismatch {
        Some(m) => Err(m),
        None => Ok((out, truncated)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_settings_are_errors_that_name_the_value() {
        for bad in ["", "0", "-1", "fast", "nan_hz"] {
            let e = bad.parse::<CloudPolicy>().expect_err(bad);
            assert!(e.contains(&format!("{bad:?}")), "{e}");
        }
        assert_eq!("5_hz".parse::<CloudPolicy>(), Ok(CloudPolicy::Rate(5.0)));
        assert_eq!(CloudPolicy::Rate(5.0).to_string(), "5_hz");
    }
}
