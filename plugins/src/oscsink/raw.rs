//! ferncap's own OSC addresses (protocol `raw`): the state exactly as ferncap holds it.
//!
//! | address | arguments | when |
//! |---|---|---|
//! | `/ferncap/names` | `i offset, i total, s name…` | first frame, when the name list changes, and every `names-interval` frames when set |
//! | `/ferncap/frame` | `i frame, h pts_ns, f confidence, T\|F tracking` | every frame, first |
//! | `/ferncap/timecode` | `s timecode, i rate_num, i rate_den` | after `/ferncap/frame`, on frames with a timecode |
//! | `/ferncap/weights` | `i offset, i total, f weight…` | every frame |
//! | `/ferncap/pose` | `f qx, f qy, f qz, f qw, f tx, f ty, f tz` | every frame, last |
//!
//! * `frame`: the state's frame number (saturates at 2³¹−1).
//! * `pts_ns`: the state's `pts_ns`, else the buffer's PTS, in ns; −1 when neither is set.
//! * `timecode`: the state's SMPTE timecode, `HH:MM:SS:FF` (`HH:MM:SS;FF` drop frame), at
//!   `rate_num / rate_den` frames per second.
//! * `confidence` in [0, 1]; `tracking` is `T` (true) or `F` (false), which carry no data bytes.
//! * Weights and names are in rig order. `total` is the number of blendshapes; `offset` is
//!   the index of the message's first item. A list that does not fit in one datagram is split
//!   into several messages, each with its `offset`; at the default `bundle-size` of 1,200
//!   bytes, up to 229 weights (5 bytes each: a tag and 4 data bytes) fit one
//!   `/ferncap/weights (i 0, i total, f …)`. Weight `i` is named by name `i`.
//! * `pose`: the rig transform in ferncap's convention: the unit quaternion (x, y, z, w) and
//!   the translation in mm of `R x + t`, head/rig space right-handed, +Y up, face toward +Z.

use rosc::{OscMessage, OscType};

use ferncap_core::state::StateRecord;

use super::packet::{TooLarge, chunked};

pub const ADDR_NAMES: &str = "/ferncap/names";
pub const ADDR_FRAME: &str = "/ferncap/frame";
pub const ADDR_WEIGHTS: &str = "/ferncap/weights";
pub const ADDR_POSE: &str = "/ferncap/pose";
pub const ADDR_TIMECODE: &str = "/ferncap/timecode";

/// `/ferncap/timecode (s "HH:MM:SS:FF", i rate_num, i rate_den)`, when the state has one.
pub fn timecode_message(rec: &StateRecord) -> Option<OscMessage> {
    let tc = rec.timecode?;
    Some(OscMessage {
        addr: ADDR_TIMECODE.to_string(),
        args: vec![
            OscType::String(tc.to_string()),
            OscType::Int(i32::try_from(tc.rate.num).unwrap_or(i32::MAX)),
            OscType::Int(i32::try_from(tc.rate.den).unwrap_or(i32::MAX)),
        ],
    })
}

/// `/ferncap/frame (i frame, h pts_ns, f confidence, T|F tracking)`; `pts_ns` −1 when unknown.
pub fn frame_message(rec: &StateRecord, pts_ns: Option<u64>) -> OscMessage {
    OscMessage {
        addr: ADDR_FRAME.to_string(),
        args: vec![
            OscType::Int(i32::try_from(rec.frame).unwrap_or(i32::MAX)),
            OscType::Long(pts_ns.map_or(-1, |p| i64::try_from(p).unwrap_or(i64::MAX))),
            OscType::Float(rec.confidence),
            OscType::Bool(rec.tracking),
        ],
    }
}

/// `/ferncap/weights (i offset, i total, f …)`, split to fit `max_msg` bytes each.
pub fn weights_messages(
    rec: &StateRecord,
    max_msg: usize,
    max_datagram: usize,
) -> Result<Vec<OscMessage>, TooLarge> {
    let items = rec
        .weights
        .iter()
        .map(|(_, v)| OscType::Float(*v))
        .collect();
    chunked(ADDR_WEIGHTS, items, max_msg, max_datagram, |_| {
        "a blendshape weight".to_string()
    })
}

/// `/ferncap/names (i offset, i total, s …)`, split to fit `max_msg` bytes each.
pub fn names_messages(
    names: &[String],
    max_msg: usize,
    max_datagram: usize,
) -> Result<Vec<OscMessage>, TooLarge> {
    let items = names.iter().map(|n| OscType::String(n.clone())).collect();
    chunked(
        ADDR_NAMES,
        items,
        max_msg,
        max_datagram,
        |item| match item {
            OscType::String(s) => {
                let short: String = s.chars().take(40).collect();
                format!("blendshape name {short:?}… ({} bytes)", s.len())
            }
            _ => "a blendshape name".to_string(),
        },
    )
}

/// `/ferncap/pose (f qx, qy, qz, qw, tx, ty, tz)`, as in the state (mm).
pub fn pose_message(rec: &StateRecord) -> OscMessage {
    OscMessage {
        addr: ADDR_POSE.to_string(),
        args: rec
            .rotation
            .iter()
            .chain(&rec.translation_mm)
            .map(|&v| OscType::Float(v))
            .collect(),
    }
}

/// A frame's messages in order: names (when `with_names`), frame, timecode (when the state
/// has one), weights, pose.
pub fn frame_messages(
    rec: &StateRecord,
    pts_ns: Option<u64>,
    with_names: bool,
    max_datagram: usize,
) -> Result<Vec<OscMessage>, TooLarge> {
    let max_msg = super::packet::max_message(max_datagram);
    let mut out = Vec::new();
    if with_names {
        out.extend(names_messages(&rec.names(), max_msg, max_datagram)?);
    }
    out.push(frame_message(rec, pts_ns));
    out.extend(timecode_message(rec));
    out.extend(weights_messages(rec, max_msg, max_datagram)?);
    out.push(pose_message(rec));
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::super::packet::{self, IMMEDIATELY, message_size};
    use super::*;

    fn record(n: usize) -> StateRecord {
        StateRecord {
            frame: 42,
            pts_ns: Some(1_400_000_000),
            timecode: None,
            weights: (0..n)
                .map(|i| (format!("shape{i:03}_L"), i as f32 / 100.0))
                .collect(),
            rotation: [0.1, 0.2, 0.3, 0.9273618],
            translation_mm: [1.5, -2.5, 40.0],
            confidence: 0.75,
            tracking: false,
        }
    }

    #[test]
    fn frame_layout() {
        let r = record(3);
        let m = frame_message(&r, r.pts_ns);
        assert_eq!(m.addr, "/ferncap/frame");
        assert_eq!(
            m.args,
            vec![
                OscType::Int(42),
                OscType::Long(1_400_000_000),
                OscType::Float(0.75),
                OscType::Bool(false),
            ]
        );
        // Encodes with type tags ",ihfF".
        let enc = rosc::encoder::encode(&rosc::OscPacket::Message(m)).unwrap();
        assert!(enc.windows(6).any(|w| w == b",ihfF\0"));
        let none = frame_message(&r, None);
        assert_eq!(none.args[1], OscType::Long(-1));
        let huge = StateRecord {
            frame: u64::MAX,
            ..r
        };
        assert_eq!(frame_message(&huge, None).args[0], OscType::Int(i32::MAX));
    }

    #[test]
    fn pose_layout_is_ferncap_convention() {
        let r = record(0);
        let m = pose_message(&r);
        assert_eq!(m.addr, "/ferncap/pose");
        let f: Vec<f32> = m
            .args
            .iter()
            .map(|a| match a {
                OscType::Float(v) => *v,
                other => panic!("{other:?}"),
            })
            .collect();
        assert_eq!(f, vec![0.1, 0.2, 0.3, 0.9273618, 1.5, -2.5, 40.0]);
    }

    #[test]
    fn weights_and_names_in_rig_order_split_to_fit() {
        for n in [0usize, 1, 53, 229, 230, 600] {
            let r = record(n);
            let msgs = frame_messages(&r, r.pts_ns, true, 1200).unwrap();
            let mut names = Vec::new();
            let mut weights = Vec::new();
            let mut order = Vec::new();
            for m in &msgs {
                assert!(message_size(m) <= packet::max_message(1200));
                if order.last() != Some(&m.addr) {
                    order.push(m.addr.clone());
                }
                let list = match m.addr.as_str() {
                    ADDR_NAMES => &mut names,
                    ADDR_WEIGHTS => &mut weights,
                    _ => continue,
                };
                assert_eq!(m.args[0], OscType::Int(list.len() as i32), "offset");
                assert_eq!(m.args[1], OscType::Int(n as i32), "total");
                list.extend(m.args[2..].iter().cloned());
            }
            assert_eq!(order, [ADDR_NAMES, ADDR_FRAME, ADDR_WEIGHTS, ADDR_POSE]);
            let expect_names: Vec<OscType> = r.names().into_iter().map(OscType::String).collect();
            let expect_weights: Vec<OscType> =
                r.weights.iter().map(|(_, v)| OscType::Float(*v)).collect();
            assert_eq!(names, expect_names);
            assert_eq!(weights, expect_weights);
            let w_msgs = msgs.iter().filter(|m| m.addr == ADDR_WEIGHTS).count();
            if n <= 229 {
                assert_eq!(w_msgs, 1, "{n} weights fit one message");
            } else if n == 230 {
                assert_eq!(w_msgs, 2);
            } else {
                assert!(w_msgs >= 3, "{n} weights need several messages");
            }
            let datagrams = packet::pack(msgs.clone(), 1200, IMMEDIATELY).unwrap();
            assert!(datagrams.iter().all(|d| d.len() <= 1200));
            assert_eq!(packet::tests::unpack(&datagrams), msgs);
        }
        let without = frame_messages(&record(2), None, false, 1200).unwrap();
        assert!(without.iter().all(|m| m.addr != ADDR_NAMES));
        assert_eq!(without.len(), 3);
        let mut r = record(2);
        let rate = ferncap_core::timecode::Rate::new(30000, 1001).unwrap();
        r.timecode = Some(ferncap_core::timecode::Timecode::parse("10:00:00;12", rate).unwrap());
        let with_tc = frame_messages(&r, None, false, 1200).unwrap();
        assert_eq!(with_tc[1].addr, ADDR_TIMECODE);
        assert_eq!(
            with_tc[1].args,
            vec![
                OscType::String("10:00:00;12".into()),
                OscType::Int(30000),
                OscType::Int(1001)
            ]
        );
    }

    #[test]
    fn an_unsendable_name_is_an_error() {
        let mut r = record(2);
        r.weights[1].0 = "n".repeat(1300);
        let err = frame_messages(&r, None, true, 1200).unwrap_err();
        assert!(err.to_string().contains("blendshape name"), "{err}");
        assert!(frame_messages(&r, None, false, 1200).is_ok());
    }
}
