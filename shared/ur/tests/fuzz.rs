//! Random and mutated bytes through every decoder: an error or a value, never a panic, and
//! never an allocation beyond one packet (the size field is 16 bits).

use softjig_ur::rtde::packet::{MAX_PAYLOAD, Packet, kind};
use softjig_ur::rtde::{Recipe, Reply, Request, Value, VarType};

/// xorshift64*: deterministic, so a failure reproduces.
struct Bytes(u64);

impl Bytes {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }

    fn fill(&mut self, n: usize) -> Vec<u8> {
        (0..n).map(|_| self.next() as u8).collect()
    }
}

fn valid_packets() -> Vec<Vec<u8>> {
    let recipe = Recipe::from_setup(
        1,
        &[
            "timestamp".into(),
            "actual_TCP_pose".into(),
            "robot_status_bits".into(),
        ],
        &["DOUBLE".into(), "VECTOR6D".into(), "UINT32".into()],
    )
    .unwrap();
    let mut values = Vec::new();
    recipe
        .encode_into(
            &[
                Value::Double(1.5),
                Value::Vector6d([0.1; 6]),
                Value::Uint32(3),
            ],
            &mut values,
        )
        .unwrap();
    let mut out: Vec<Vec<u8>> = [
        Request::ProtocolVersion(2).to_packet(),
        Request::SetupOutputs {
            frequency: 500.0,
            variables: vec!["timestamp".into(), "actual_q".into()],
        }
        .to_packet(),
        Reply::OutputSetup {
            recipe: 1,
            types: vec!["DOUBLE".into(), "VECTOR6D".into(), "UINT32".into()],
        }
        .to_packet(),
        Reply::Data { recipe: 1, values }.to_packet(),
    ]
    .into_iter()
    .map(|p| p.unwrap().to_bytes())
    .collect();
    out.push(vec![0, 3, kind::START]);
    out
}

fn decode_all(bytes: &[u8], recipe: &Recipe) {
    let mut rest = bytes;
    while let Ok(Some((p, used))) = Packet::parse(rest) {
        assert!(p.payload.len() <= MAX_PAYLOAD);
        let _ = Request::decode(&p);
        if let Ok(Reply::Data { recipe: id, values }) = Reply::decode(&p) {
            let _ = recipe.decode(id, &values);
        }
        rest = &rest[used..];
    }
    let mut stream = bytes;
    while let Ok(p) = Packet::read_from(&mut stream) {
        let _ = Reply::decode(&p);
    }
}

#[test]
fn random_and_mutated_bytes_never_panic() {
    let recipe = Recipe::from_setup(
        1,
        &[
            "timestamp".into(),
            "actual_TCP_pose".into(),
            "robot_status_bits".into(),
        ],
        &["DOUBLE".into(), "VECTOR6D".into(), "UINT32".into()],
    )
    .unwrap();
    let mut rng = Bytes(0x5EED_1234_ABCD_0001);
    // Random bytes, with a plausible header now and then.
    for _ in 0..20_000 {
        let n = rng.below(96);
        let mut b = rng.fill(n);
        if n >= 3 && rng.below(2) == 0 {
            let size = rng.below(n + 8).max(1) as u16;
            b[..2].copy_from_slice(&size.to_be_bytes());
            b[2] = *b"VvMUOISP".get(rng.below(8)).unwrap();
        }
        decode_all(&b, &recipe);
    }
    // Valid packets with bytes flipped, cut short or lengthened.
    let valid = valid_packets();
    for _ in 0..20_000 {
        let mut b = valid[rng.below(valid.len())].clone();
        match rng.below(3) {
            0 => {
                let i = rng.below(b.len());
                b[i] ^= 1 << rng.below(8);
            }
            1 => b.truncate(rng.below(b.len())),
            _ => {
                let n = rng.below(16);
                b.extend(rng.fill(n));
            }
        }
        decode_all(&b, &recipe);
    }
    // Every type name decodes or is refused by name.
    for t in VarType::ALL {
        assert_eq!(VarType::from_name(t.name()), Ok(t));
    }
}

#[test]
fn an_oversize_size_field_allocates_at_most_one_packet() {
    // 0xffff claims 65532 payload bytes; only 10 follow: incomplete, not an allocation of more.
    let mut b = vec![0xff, 0xff, kind::DATA_PACKAGE];
    b.extend([0u8; 10]);
    assert_eq!(Packet::parse(&b), Ok(None));
    let mut r: &[u8] = &b;
    assert!(Packet::read_from(&mut r).is_err());
}
