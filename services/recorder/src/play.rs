//! Replay's logic, without IPC: which topics a replay feeds and which it compares, the order it
//! feeds them in, and the diff of what the services answered against what the bag holds.
//!
//! A replay runs some services live (`--only grader,planner`) and plays them the topics they
//! consume, as recorded; what they publish is compared with the bag by `request_id`: a grade
//! answers the grade request of the same id, a plan the plan request. At `--speed max` the
//! replay goes in lock-step: a request, the inputs its answer used (a grade's cloud, named by its
//! `cloud_seq`), then the answer, then the next request; at a finite speed every input goes out at
//! its recorded time divided by the speed, and the answers are collected as they come.

pub use softjig_shared::bag::{BagMessage, LIVE, Speed, parse_live};
use softjig_shared::bag::{diff, layout_of};
use softjig_shared::msg::ServiceId;
use softjig_shared::topics::{
    CavityGrades, Clouds, GradeRequests, Heartbeats, PlacementGrades, PlanRequests, Plans,
    Sightings, StatusReports, StatusRequests, TOPICS, Topic, TopicInfo,
};
use softjig_shared::wire::{self, WireType};

/// Liveness topics: every process has its own; a replay neither feeds nor compares them.
fn liveness(t: &TopicInfo) -> bool {
    [
        Heartbeats::INFO.name,
        StatusRequests::INFO.name,
        StatusReports::INFO.name,
    ]
    .contains(&t.name)
}

/// The topics a replay of `only` publishes: consumed by one of them, produced by none.
pub fn inputs(only: &[ServiceId]) -> Vec<&'static TopicInfo> {
    TOPICS
        .iter()
        .filter(|t| !liveness(t))
        .filter(|t| t.consumers.iter().any(|c| only.contains(c)))
        .filter(|t| !t.producers.iter().any(|p| only.contains(p)))
        .collect()
}

/// The topics a replay of `only` compares: produced by one of them.
pub fn outputs(only: &[ServiceId]) -> Vec<&'static TopicInfo> {
    TOPICS
        .iter()
        .filter(|t| !liveness(t))
        .filter(|t| t.producers.iter().any(|p| only.contains(p)))
        .collect()
}

/// A topic's `u64` field of a message's bytes.
pub fn u64_field(topic: &str, field: &str, data: &[u8]) -> Option<u64> {
    crate::service::u64_at(data, layout_of(topic)?.u64_field(field))
}

/// The answer topics of a request topic.
fn answers_to(topic: &str) -> &'static [&'static str] {
    if topic == PlanRequests::INFO.name {
        &[Plans::INFO.name]
    } else if topic == GradeRequests::INFO.name {
        &[
            CavityGrades::INFO.name,
            PlacementGrades::INFO.name,
            Sightings::INFO.name,
        ]
    } else {
        &[]
    }
}

/// One step of a replay.
#[derive(Debug, Clone, PartialEq)]
pub enum Step {
    /// Publish the bag's message `index`.
    Publish(usize),
    /// Request `request_id` cannot be replayed as recorded (`why`: the cloud its answer used
    /// is not in the bag); it is not published, and the comparison says why.
    Unreplayable {
        /// The request.
        request_id: u64,
        /// Why.
        why: String,
    },
    /// Wait for the answer to request `request_id` on one of `topics`.
    Await {
        /// The request.
        request_id: u64,
        /// Where its answer comes.
        topics: &'static [&'static str],
    },
}

/// The steps of a replay of `only` over `bag` (messages in file order) at `speed`, and when
/// each publication is due (ns after the start; 0 at `Max`).
pub fn schedule(bag: &[BagMessage], only: &[ServiceId], speed: Speed) -> Vec<(u64, Step)> {
    let ins = inputs(only);
    let outs = outputs(only);
    let is_input = |topic: &str| ins.iter().any(|t| t.name == topic);
    let start = bag.first().map_or(0, |m| m.log_ns);
    let mut steps = Vec::new();
    match speed {
        Speed::Factor(f) => {
            for (i, m) in bag.iter().enumerate().filter(|(_, m)| is_input(&m.topic)) {
                steps.push((((m.log_ns - start) as f64 / f) as u64, Step::Publish(i)));
            }
        }
        Speed::Max => {
            for (i, m) in bag.iter().enumerate() {
                // Clouds go with the request whose answer used them, below.
                if !is_input(&m.topic) || m.topic == Clouds::INFO.name {
                    continue;
                }
                steps.push((0, Step::Publish(i)));
                let answers = answers_to(&m.topic);
                let Some(id) = u64_field(&m.topic, "request_id", &m.data) else {
                    continue;
                };
                // The recorded answer, if the replayed services give it (an answer on an
                // output topic of theirs).
                let answer = bag.iter().find(|a| {
                    answers.contains(&a.topic.as_str())
                        && outs.iter().any(|t| t.name == a.topic)
                        && u64_field(&a.topic, "request_id", &a.data) == Some(id)
                });
                let Some(answer) = answer else { continue };
                if let Some(seq) = u64_field(&answer.topic, "cloud_seq", &answer.data)
                    && is_input(Clouds::INFO.name)
                {
                    match bag.iter().position(|c| {
                        c.topic == Clouds::INFO.name
                            && u64_field(&c.topic, "seq", &c.data) == Some(seq)
                    }) {
                        Some(c) => steps.push((0, Step::Publish(c))),
                        None => {
                            // Without its frame the grader would grade the next request's.
                            steps.pop();
                            steps.push((
                                0,
                                Step::Unreplayable {
                                    request_id: id,
                                    why: format!(
                                        "the cloud its grade used (seq {seq}) is not in the bag"
                                    ),
                                },
                            ));
                            continue;
                        }
                    }
                }
                steps.push((
                    0,
                    Step::Await {
                        request_id: id,
                        topics: answers,
                    },
                ));
            }
        }
    }
    steps
}

/// One difference between the bag and the replay.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Difference {
    /// The topic.
    pub topic: String,
    /// The request the message answers.
    pub request_id: u64,
    /// What differs: `field: old → new` per field, or that one side has no such message.
    pub fields: Vec<String>,
}

/// The comparison of a replay with its bag.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Comparison {
    /// Answers compared.
    pub compared: usize,
    /// Answers identical to the bit.
    pub identical: usize,
    /// Every difference.
    pub differences: Vec<Difference>,
    /// From the first input published to the last answer, s (0 before a replay).
    pub elapsed_s: f64,
    /// Clouds published.
    pub clouds_fed: u64,
}

impl Comparison {
    /// True when every answer was identical and none was missing or extra.
    pub fn identical(&self) -> bool {
        self.differences.is_empty()
    }
}

/// Compares the answers on `only`'s output topics: the bag's (`recorded`) against the
/// replay's (`replayed`), matched by topic and `request_id`.
pub fn compare(recorded: &[BagMessage], replayed: &[BagMessage], only: &[ServiceId]) -> Comparison {
    compare_skipping(recorded, replayed, only, &[])
}

/// [`compare`], with the requests the replay could not replay and why: their answers are
/// differences with that reason, not "no answer".
pub fn compare_skipping(
    recorded: &[BagMessage],
    replayed: &[BagMessage],
    only: &[ServiceId],
    skipped: &[(u64, String)],
) -> Comparison {
    let outs = outputs(only);
    let keyed = |m: &BagMessage| {
        outs.iter()
            .any(|t| t.name == m.topic)
            .then(|| u64_field(&m.topic, "request_id", &m.data))
            .flatten()
    };
    let mut c = Comparison::default();
    for r in recorded {
        let Some(id) = keyed(r) else { continue };
        c.compared += 1;
        let again = replayed
            .iter()
            .find(|m| m.topic == r.topic && keyed(m) == Some(id));
        match again {
            Some(m) if m.data == r.data => c.identical += 1,
            Some(m) => {
                let layout: WireType = layout_of(&r.topic).unwrap_or(WireType::Text {
                    capacity: 0,
                    size: 0,
                });
                let mut fields = Vec::new();
                match (
                    wire::decode(&layout, &r.data),
                    wire::decode(&layout, &m.data),
                ) {
                    (Ok(a), Ok(b)) => diff("", &a, &b, &mut fields),
                    _ => fields.push("the bytes differ (undecodable)".into()),
                }
                if fields.is_empty() {
                    // Equal values, different bytes: -0.0 against 0.0, or NaN payloads.
                    fields.push("the bytes differ (equal values)".into());
                }
                c.differences.push(Difference {
                    topic: r.topic.clone(),
                    request_id: id,
                    fields,
                });
            }
            None => c.differences.push(Difference {
                topic: r.topic.clone(),
                request_id: id,
                fields: vec![
                    skipped
                        .iter()
                        .find(|(s, _)| *s == id)
                        .map_or("no answer in the replay".into(), |(_, why)| {
                            format!("not replayed: {why}")
                        }),
                ],
            }),
        }
    }
    for m in replayed {
        let Some(id) = keyed(m) else { continue };
        if !recorded
            .iter()
            .any(|r| r.topic == m.topic && keyed(r) == Some(id))
        {
            c.differences.push(Difference {
                topic: m.topic.clone(),
                request_id: id,
                fields: vec!["an answer the bag does not have".into()],
            });
        }
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;
    use softjig_shared::msg::{
        CavityGrade, FrameId, GradeKind, GradeOutcome, GradeRequest, Pose, Reason,
    };
    use softjig_shared::wire::encode_into;

    fn msg<T: wire::WireLayout>(topic: &str, log_ns: u64, value: &T) -> BagMessage {
        let mut data = Vec::new();
        encode_into(value, &mut data);
        BagMessage {
            topic: topic.into(),
            log_ns,
            publish_ns: log_ns,
            data,
        }
    }

    fn request(id: u64) -> GradeRequest {
        GradeRequest {
            stamp_ns: 0,
            request_id: id,
            plan_request_id: 1,
            kind: GradeKind::Cavity,
            expected: Pose::identity(FrameId::World),
        }
    }

    fn grade(id: u64, seq: u64, rmse: f64) -> CavityGrade {
        CavityGrade {
            request_id: id,
            cloud_seq: seq,
            outcome: GradeOutcome::Pass,
            transformation: Pose::identity(FrameId::Jig),
            fitness: 0.9,
            inlier_rmse_m: rmse,
            correspondences: 100,
            limit_m: 1e-3,
            reason: Reason::empty(),
        }
    }

    fn cloud(seq: u64, log_ns: u64) -> BagMessage {
        let h = softjig_shared::msg::CloudHeader {
            seq,
            ..Default::default()
        };
        msg(Clouds::INFO.name, log_ns, &h)
    }

    #[test]
    fn a_grader_replay_feeds_plans_requests_and_clouds_and_compares_grades() {
        let only = parse_live("grader").expect("grader");
        let ins: Vec<_> = inputs(&only).iter().map(|t| t.name).collect();
        assert_eq!(
            ins,
            [
                "softjig/plan",
                "softjig/camera/cloud",
                "softjig/grade/request"
            ]
        );
        let outs: Vec<_> = outputs(&only).iter().map(|t| t.name).collect();
        assert_eq!(
            outs,
            [
                "softjig/grade/cavity",
                "softjig/grade/placement",
                "softjig/grade/sighting"
            ]
        );
        // With the planner too, the plans are the replayed planner's, not the bag's.
        let both = parse_live("grader,planner").expect("both");
        assert!(!inputs(&both).iter().any(|t| t.name == "softjig/plan"));
        assert!(
            inputs(&both)
                .iter()
                .any(|t| t.name == "softjig/plan/request")
        );
    }

    #[test]
    fn at_max_speed_each_request_goes_with_the_cloud_its_grade_used_then_waits() {
        let bag = vec![
            cloud(1, 10),
            msg(GradeRequests::INFO.name, 20, &request(7)),
            cloud(2, 30),
            cloud(3, 40),
            msg(CavityGrades::INFO.name, 50, &grade(7, 3, 1e-4)),
        ];
        let only = [ServiceId::Grader];
        let steps: Vec<Step> = schedule(&bag, &only, Speed::Max)
            .into_iter()
            .map(|(_, s)| s)
            .collect();
        assert_eq!(
            steps,
            [
                Step::Publish(1),
                Step::Publish(3),
                Step::Await {
                    request_id: 7,
                    topics: answers_to(GradeRequests::INFO.name)
                }
            ]
        );
        // A grade whose cloud the bag lost is not replayed, and says why.
        let lost = vec![
            msg(GradeRequests::INFO.name, 20, &request(7)),
            cloud(2, 30),
            msg(CavityGrades::INFO.name, 50, &grade(7, 3, 1e-4)),
        ];
        let steps = schedule(&lost, &only, Speed::Max);
        assert!(
            matches!(&steps[..], [(0, Step::Unreplayable { request_id: 7, why })] if why.contains("seq 3")),
            "{steps:?}"
        );
        let c = compare_skipping(&lost, &[], &only, &[(7, "seq 3 lost".into())]);
        assert_eq!(c.differences[0].fields, ["not replayed: seq 3 lost"]);
        // As recorded: every input at its time (from the first message), here twice as fast.
        let timed = schedule(&bag, &only, Speed::Factor(2.0));
        assert_eq!(timed.len(), 4);
        assert_eq!(timed[3], (15, Step::Publish(3)));
    }

    #[test]
    fn the_comparison_names_the_field_that_changed_and_missing_or_extra_answers() {
        let only = [ServiceId::Grader];
        let recorded = vec![
            msg(CavityGrades::INFO.name, 1, &grade(7, 3, 1e-4)),
            msg(CavityGrades::INFO.name, 2, &grade(8, 4, 2e-4)),
        ];
        let same = compare(&recorded, &recorded, &only);
        assert!(same.identical() && same.identical == 2, "{same:?}");
        let replayed = vec![
            msg(CavityGrades::INFO.name, 1, &grade(7, 3, 1.5e-4)),
            msg(CavityGrades::INFO.name, 3, &grade(9, 5, 1e-4)),
        ];
        let c = compare(&recorded, &replayed, &only);
        assert_eq!(c.compared, 2);
        assert_eq!(c.identical, 0);
        assert_eq!(c.differences.len(), 3, "{c:?}");
        assert_eq!(c.differences[0].fields, ["inlier_rmse_m: 0.0001 → 0.00015"]);
        assert_eq!(c.differences[1].fields, ["no answer in the replay"]);
        assert_eq!(c.differences[2].request_id, 9);
    }

    #[test]
    fn bad_replay_settings_name_the_value() {
        assert!(
            parse_live("grader,supervisor")
                .unwrap_err()
                .contains("\"supervisor\"")
        );
        assert!(parse_live("").is_err());
        assert_eq!("max".parse::<Speed>(), Ok(Speed::Max));
        assert_eq!("2".parse::<Speed>(), Ok(Speed::Factor(2.0)));
        for bad in ["0", "-1", "fast", "inf"] {
            assert!(bad.parse::<Speed>().unwrap_err().contains(bad));
        }
    }
}
