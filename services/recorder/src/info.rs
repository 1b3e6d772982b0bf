//! Reading a bag back: its topics, counts, rates and sizes (`cargo xtask bag info`), also of a
//! bag whose recorder was killed (read up to its last complete chunk, and said so).

use crate::bag::{LOSSES, Losses};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One channel of a bag.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct TopicSummary {
    /// The channel's topic (the iceoryx2 service name).
    pub topic: String,
    /// Its schema's name (the payload type).
    pub schema: String,
    /// Its schema's encoding.
    pub schema_encoding: String,
    /// Its messages' encoding.
    pub message_encoding: String,
    /// Messages read.
    pub messages: u64,
    /// Bytes of message data (uncompressed).
    pub bytes: u64,
    /// First and last log time, `CLOCK_MONOTONIC` ns (0 when it has no message).
    pub first_ns: u64,
    /// The last log time.
    pub last_ns: u64,
}

impl TopicSummary {
    /// Messages per second between its first and last message (0 for fewer than two).
    pub fn rate_hz(&self) -> f64 {
        if self.messages < 2 || self.last_ns <= self.first_ns {
            return 0.0;
        }
        (self.messages - 1) as f64 / ((self.last_ns - self.first_ns) as f64 * 1e-9)
    }
}

/// What a bag holds.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BagInfo {
    /// The file.
    pub path: PathBuf,
    /// Its size on disk, bytes.
    pub file_bytes: u64,
    /// Why reading stopped before the end, for a bag that was not finished (its recorder was
    /// killed, or its disk filled); `None` for a complete bag.
    pub truncated: Option<String>,
    /// The `softjig` metadata record.
    pub metadata: BTreeMap<String, String>,
    /// Per topic, what the recorder counted as lost or left out (the bag's closing record);
    /// `None` for a bag without one (not finished, or written by an older recorder).
    pub losses: Option<BTreeMap<String, Losses>>,
    /// Every channel, in the order they were added (the topic table's).
    pub topics: Vec<TopicSummary>,
}

impl BagInfo {
    /// Messages in all channels.
    pub fn messages(&self) -> u64 {
        self.topics.iter().map(|t| t.messages).sum()
    }

    /// From the first message to the last, s.
    pub fn duration_s(&self) -> f64 {
        let first = self
            .topics
            .iter()
            .filter(|t| t.messages > 0)
            .map(|t| t.first_ns)
            .min();
        let last = self.topics.iter().map(|t| t.last_ns).max();
        match (first, last) {
            (Some(f), Some(l)) if l > f => (l - f) as f64 * 1e-9,
            _ => 0.0,
        }
    }

    /// The table `bag info` prints.
    pub fn table(&self) -> String {
        use std::fmt::Write as _;
        let mut out = format!(
            "{}: {} messages over {:.1} s, {:.1} MB on disk{}\n",
            self.path.display(),
            self.messages(),
            self.duration_s(),
            self.file_bytes as f64 / 1e6,
            match &self.truncated {
                Some(why) => format!(" (not finished: read up to the last complete chunk; {why})"),
                None => String::new(),
            }
        );
        let _ = writeln!(
            out,
            "{:<28} {:<16} {:>9} {:>10} {:>12}",
            "topic", "type", "messages", "rate Hz", "MB (raw)"
        );
        for t in &self.topics {
            let _ = writeln!(
                out,
                "{:<28} {:<16} {:>9} {:>10.1} {:>12.3}",
                t.topic,
                t.schema,
                t.messages,
                t.rate_hz(),
                t.bytes as f64 / 1e6
            );
        }
        match &self.losses {
            None => out.push_str("losses: unknown (the bag has no closing record of them)\n"),
            Some(l) if l.values().all(|l| l.lost() == 0) => {
                out.push_str("losses: none (nothing dropped, no gap in any seq)\n");
            }
            Some(l) => {
                for (topic, l) in l.iter().filter(|(_, l)| l.lost() > 0) {
                    let _ = writeln!(
                        out,
                        "losses: {topic}: {} dropped by the recorder, {} missed (gaps in seq), \
                         {} drains found a full buffer",
                        l.dropped, l.missed, l.full_buffers
                    );
                }
            }
        }
        out
    }
}

pub use softjig_shared::bag::{BagMessage, for_each_message};

/// Reads `path`.
pub fn read(path: &Path) -> Result<BagInfo, String> {
    let file_bytes = std::fs::metadata(path)
        .map_err(|e| format!("{}: {e}", path.display()))?
        .len();
    let mut topics: Vec<TopicSummary> = Vec::new();
    let truncated = for_each_message(path, |m| {
        let i = match topics.iter().position(|t| t.topic == m.channel.topic) {
            Some(i) => i,
            None => {
                let (schema, schema_encoding) = m
                    .channel
                    .schema
                    .as_ref()
                    .map(|s| (s.name.clone(), s.encoding.clone()))
                    .unwrap_or_default();
                topics.push(TopicSummary {
                    topic: m.channel.topic.clone(),
                    schema,
                    schema_encoding,
                    message_encoding: m.channel.message_encoding.clone(),
                    first_ns: m.log_time,
                    ..TopicSummary::default()
                });
                topics.len() - 1
            }
        };
        let t = &mut topics[i];
        t.messages += 1;
        t.bytes += m.data.len() as u64;
        t.first_ns = t.first_ns.min(m.log_time);
        t.last_ns = t.last_ns.max(m.log_time);
    })?;
    let (metadata, losses) = read_metadata(path).unwrap_or_default();
    // Channels with no message still belong in the table, with their schema.
    for (topic, schema) in read_channels(path).unwrap_or_default() {
        if !topics.iter().any(|t| t.topic == topic) {
            topics.push(TopicSummary {
                topic,
                schema,
                ..TopicSummary::default()
            });
        }
    }
    let order = |name: &str| {
        softjig_shared::topics::TOPICS
            .iter()
            .position(|t| t.name == name)
            .unwrap_or(usize::MAX)
    };
    topics.sort_by_key(|t| order(&t.topic));
    Ok(BagInfo {
        path: path.to_path_buf(),
        file_bytes,
        truncated,
        metadata,
        losses,
        topics,
    })
}

/// The records of the data section, up to the first error.
fn records(path: &Path, mut each: impl FnMut(mcap::records::Record<'_>)) -> Result<(), String> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let reader = mcap::read::LinearReader::new_with_options(
        &bytes,
        mcap::read::Options::IgnoreEndMagic.into(),
    )
    .map_err(|e| e.to_string())?;
    for r in reader {
        match r {
            Ok(r) => each(r),
            Err(_) => break,
        }
    }
    Ok(())
}

/// The `softjig` record, and the closing [`LOSSES`] record if the bag has one.
type Records = (BTreeMap<String, String>, Option<BTreeMap<String, Losses>>);

fn read_metadata(path: &Path) -> Result<Records, String> {
    let mut out: Records = Default::default();
    records(path, |r| match r {
        mcap::records::Record::Metadata(m) if m.name == "softjig" => out.0 = m.metadata,
        mcap::records::Record::Metadata(m) if m.name == LOSSES => {
            out.1 = Some(
                m.metadata
                    .iter()
                    .map(|(t, v)| (t.clone(), serde_json::from_str(v).unwrap_or_default()))
                    .collect(),
            );
        }
        _ => {}
    })?;
    Ok(out)
}

/// Every channel's topic and schema name (channels are written outside chunks too).
fn read_channels(path: &Path) -> Result<Vec<(String, String)>, String> {
    let mut schemas: BTreeMap<u16, String> = BTreeMap::new();
    let mut out = Vec::new();
    records(path, |r| match r {
        mcap::records::Record::Schema { header, .. } => {
            schemas.insert(header.id, header.name);
        }
        mcap::records::Record::Channel(c) => {
            let name = schemas.get(&c.schema_id).cloned().unwrap_or_default();
            if !out.iter().any(|(t, _): &(String, String)| *t == c.topic) {
                out.push((c.topic, name));
            }
        }
        _ => {}
    })?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bag::BagWriter;
    use softjig_shared::msg::{CellState, PartId, Reason, SupervisorState};
    use softjig_shared::topics::{SupervisorStates, Topic, VacuumCommands};
    use softjig_shared::wire::{self, WireLayout};

    fn state(cycle: u32) -> SupervisorState {
        SupervisorState {
            stamp_ns: 1_000 + u64::from(cycle),
            state: CellState::Press,
            cycle,
            part: PartId::new("a"),
            attempt: 1,
            reason: Reason::new("unit test"),
        }
    }

    /// A disk that fills mid-run, as the kernel reports it: the bag's file descriptor is
    /// pointed at `/dev/full` (which answers every write with ENOSPC) after its first chunk.
    /// The bag fails at its next flush and says why, counts what came after as dropped, and
    /// the file reads up to the chunk written before the disk filled.
    #[test]
    fn a_disk_full_mid_run_fails_the_bag_with_the_reason_and_counts_the_rest_as_dropped() {
        let dir = std::env::temp_dir().join(format!("sj_bag_full_{}", std::process::id()));
        let path = dir.join("full.mcap");
        let meta = BTreeMap::from([("instance".to_string(), "unit".to_string())]);
        let mut bag = BagWriter::create(&path, &meta).expect("create");
        let states = bag
            .add_topic(&SupervisorStates::INFO, &SupervisorState::wire_type())
            .expect("add");
        let mut data = Vec::new();
        wire::encode_into(&state(0), &mut data);
        for c in 0..3 {
            bag.write(states, 10 + c, 0, &data);
        }
        bag.flush(100);
        assert_eq!(bag.error(), None);
        // The disk fills: the bag's descriptor now writes to /dev/full.
        let fd = std::fs::read_dir("/proc/self/fd")
            .expect("/proc/self/fd")
            .flatten()
            .find(|e| std::fs::read_link(e.path()).is_ok_and(|l| l == path))
            .and_then(|e| e.file_name().to_str()?.parse::<i32>().ok())
            .expect("the bag's descriptor");
        let device = std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/full")
            .expect("/dev/full");
        // SAFETY: both descriptors are open; dup2 replaces the bag's with the device's.
        assert!(unsafe { libc::dup2(std::os::fd::AsRawFd::as_raw_fd(&device), fd) } >= 0);
        for c in 0..3 {
            bag.write(states, 200 + c, 0, &data);
        }
        bag.flush(300);
        let error = bag.error().expect("the flush failed").to_string();
        assert!(error.contains("No space left on device"), "{error}");
        for c in 0..4 {
            bag.write(states, 400 + c, 0, &data);
        }
        let (stats, finished) = bag.finish();
        assert_eq!(
            (stats[0].messages, stats[0].dropped),
            (3, 7),
            "the three flushed are written; the three in the failed chunk and the four after \
             it dropped: {stats:?}"
        );
        let finished = finished.expect("a failed bag reports it");
        assert!(
            finished.starts_with(&format!("{}: ", path.display()))
                && finished.contains("No space left on device"),
            "{finished}"
        );
        let read = read(&path).expect("the bag reads up to the full disk");
        assert!(read.truncated.is_some(), "{}", read.table());
        let t = read
            .topics
            .iter()
            .find(|t| t.topic == "softjig/supervisor/state");
        assert_eq!(t.map(|t| t.messages), Some(3), "{}", read.table());
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A disk already full when the recorder starts: the bag opens failed, says why, and
    /// counts what the recorder hands it as dropped (the recorder goes on without it).
    #[test]
    fn a_full_disk_at_the_start_fails_the_bag_as_it_opens() {
        let full = std::path::Path::new("/dev/full");
        let mut bag = BagWriter::create(full, &BTreeMap::new()).expect("opens");
        let error = bag
            .error()
            .expect("the header could not be written")
            .to_string();
        assert!(error.contains("No space left on device"), "{error}");
        let states = bag
            .add_topic(&SupervisorStates::INFO, &SupervisorState::wire_type())
            .expect("a failed bag still takes its channels");
        let mut data = Vec::new();
        wire::encode_into(&state(0), &mut data);
        bag.write(states, 10, 0, &data);
        let (stats, finished) = bag.finish();
        assert_eq!((stats[0].messages, stats[0].dropped), (0, 1), "{stats:?}");
        assert!(finished.is_some_and(|e| e.starts_with("/dev/full: flushing: No space")));
    }

    #[test]
    fn a_finished_bag_reads_back_with_its_counts_and_an_unflushed_chunk_is_lost_not_garbled() {
        let dir = std::env::temp_dir().join(format!("sj_bag_unit_{}", std::process::id()));
        let path = dir.join("unit.mcap");
        let meta = BTreeMap::from([("instance".to_string(), "unit".to_string())]);
        let mut bag = BagWriter::create(&path, &meta).expect("create");
        let layout = SupervisorState::wire_type();
        let states = bag
            .add_topic(&SupervisorStates::INFO, &layout)
            .expect("add");
        bag.add_topic(
            &VacuumCommands::INFO,
            &softjig_shared::msg::VacuumCommand::wire_type(),
        )
        .expect("add");
        let mut data = Vec::new();
        for c in 0..5 {
            data.clear();
            wire::encode_into(&state(c), &mut data);
            bag.write(states, 10 + u64::from(c), 1_000 + u64::from(c), &data);
        }
        bag.flush(100);
        // What a SIGKILL here would leave: five messages in a closed chunk, three in an open one.
        for c in 5..8 {
            data.clear();
            wire::encode_into(&state(c), &mut data);
            bag.write(states, 20 + u64::from(c), 0, &data);
        }
        let killed = dir.join("killed.mcap");
        std::fs::copy(&path, &killed).expect("copy");
        // As the recorder merges its counters before it finishes: two samples it never saw.
        bag.stats[0].missed = 2;
        bag.stats[0].full_buffers = 1;
        let (stats, error) = bag.finish();
        assert_eq!(error, None);
        assert_eq!(stats[0].messages, 8);

        let full = read(&path).expect("read");
        assert_eq!(full.truncated, None);
        assert_eq!(
            full.metadata.get("instance").map(String::as_str),
            Some("unit")
        );
        let named = |i: &BagInfo, topic: &str| {
            i.topics
                .iter()
                .find(|t| t.topic == topic)
                .cloned()
                .unwrap_or_else(|| panic!("no {topic}: {}", i.table()))
        };
        let losses = full
            .losses
            .clone()
            .expect("a finished bag records its losses");
        assert_eq!(
            losses.get("softjig/supervisor/state").copied(),
            Some(Losses {
                missed: 2,
                full_buffers: 1,
                ..Losses::default()
            })
        );
        assert_eq!(
            losses.get("softjig/vacuum/command"),
            Some(&Losses::default())
        );
        assert!(
            full.table()
                .contains("losses: softjig/supervisor/state: 0 dropped by the recorder, 2 missed"),
            "{}",
            full.table()
        );
        let t = named(&full, "softjig/supervisor/state");
        assert_eq!(t.messages, 8);
        assert_eq!(t.schema, "SupervisorState");
        assert_eq!(t.bytes, 8 * core::mem::size_of::<SupervisorState>() as u64);
        // The empty channel is listed too.
        assert!(
            full.topics
                .iter()
                .any(|t| t.topic == "softjig/vacuum/command" && t.messages == 0)
        );
        let mut decoded = Vec::new();
        for_each_message(&path, |m| {
            decoded.push(wire::decode(&layout, &m.data).expect("decode")["cycle"].clone());
        })
        .expect("read");
        assert_eq!(decoded, (0..8).collect::<Vec<u32>>());

        let cut = read(&killed).expect("read the killed bag");
        assert!(cut.truncated.is_some(), "{}", cut.table());
        assert_eq!(
            cut.losses, None,
            "a killed recorder wrote no closing record"
        );
        assert!(cut.table().contains("losses: unknown"), "{}", cut.table());
        assert_eq!(
            named(&cut, "softjig/supervisor/state").messages,
            5,
            "{}",
            cut.table()
        );
        assert!(read(&dir.join("missing.mcap")).is_err());
        std::fs::write(dir.join("text.mcap"), "not a bag").expect("write");
        let e = read(&dir.join("text.mcap")).expect_err("not MCAP");
        assert!(e.contains("text.mcap"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
