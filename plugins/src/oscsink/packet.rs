//! OSC sizes, chunked messages and bundle packing, so that no datagram exceeds a size limit.
//!
//! A frame's messages are packed, in order, into as few OSC bundles as fit in `max` bytes
//! each (oscsink's `bundle-size`, 1,200 by default: below the usual 1,280-byte IPv6 minimum
//! MTU and the 1,500-byte Ethernet MTU, so no datagram is ever fragmented). A list message
//! that cannot fit whole (`/ferncap/weights`, `/ferncap/names`) is built in chunks by
//! [`chunked`], each chunk naming the offset of its first item and the total item count.
//!
//! The bundle timetag is always "immediately" (`0x00000000_00000001`): oscsink renders each
//! frame at its clock time (BaseSink `sync`), so a datagram leaves when the frame is due; the
//! frame's own time travels inside the messages (`/VMC/Ext/T`, `/ferncap/frame`).

use std::fmt;

use rosc::{OscBundle, OscMessage, OscPacket, OscTime, OscType};

/// Default and recommended largest datagram, bytes.
pub const DEFAULT_MAX_DATAGRAM: usize = 1200;

/// `#bundle\0` and the 8-byte timetag.
pub const BUNDLE_HEADER: usize = 16;

/// Each bundle element is preceded by its 4-byte size.
pub const ELEMENT_PREFIX: usize = 4;

/// The OSC "immediately" timetag.
pub const IMMEDIATELY: OscTime = OscTime {
    seconds: 0,
    fractional: 1,
};

/// The largest message that fits alone in a bundle of `max_datagram` bytes.
pub fn max_message(max_datagram: usize) -> usize {
    max_datagram.saturating_sub(BUNDLE_HEADER + ELEMENT_PREFIX)
}

/// A message that cannot be sent in a datagram of the allowed size.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TooLarge {
    /// The message's address.
    pub addr: String,
    /// What does not fit, for the error text (e.g. `blendshape name "…"`).
    pub what: String,
    /// Bytes it needs in a bundle.
    pub needed: usize,
    /// The datagram size limit.
    pub max_datagram: usize,
}

impl fmt::Display for TooLarge {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} needs a {}-byte datagram for {}, more than bundle-size {}",
            self.what, self.needed, self.addr, self.max_datagram
        )
    }
}

impl std::error::Error for TooLarge {}

fn pad4(n: usize) -> usize {
    (n + 3) & !3
}

/// Encoded size of an OSC string: the bytes, a NUL, padded to 4.
pub fn string_size(s: &str) -> usize {
    pad4(s.len() + 1)
}

fn tag_count(arg: &OscType) -> usize {
    match arg {
        OscType::Array(a) => 2 + a.content.iter().map(tag_count).sum::<usize>(),
        _ => 1,
    }
}

/// Encoded size of an argument's data (its type tag is counted by [`message_size`]).
pub fn arg_size(arg: &OscType) -> usize {
    match arg {
        OscType::Int(_)
        | OscType::Float(_)
        | OscType::Char(_)
        | OscType::Color(_)
        | OscType::Midi(_) => 4,
        OscType::Long(_) | OscType::Double(_) | OscType::Time(_) => 8,
        OscType::String(s) => string_size(s),
        OscType::Blob(b) => 4 + pad4(b.len()),
        OscType::Bool(_) | OscType::Nil | OscType::Inf => 0,
        OscType::Array(a) => a.content.iter().map(arg_size).sum(),
    }
}

/// Size of the type tag string `,tags…` with its NUL and padding.
fn tags_size(tags: usize) -> usize {
    pad4(1 + tags + 1)
}

/// Encoded size of a message, as `rosc::encoder::encode` writes it.
pub fn message_size(msg: &OscMessage) -> usize {
    string_size(&msg.addr)
        + tags_size(msg.args.iter().map(tag_count).sum())
        + msg.args.iter().map(arg_size).sum::<usize>()
}

/// Splits a list into messages `addr (i offset, i total, item…)`, each at most `max_msg`
/// bytes, in order. An empty list gives one message `addr (i 0, i 0)`.
pub fn chunked(
    addr: &str,
    items: Vec<OscType>,
    max_msg: usize,
    max_datagram: usize,
    what: impl Fn(&OscType) -> String,
) -> Result<Vec<OscMessage>, TooLarge> {
    let total = items.len();
    let total_arg = OscType::Int(i32::try_from(total).unwrap_or(i32::MAX));
    // Address and the two int arguments' data.
    let fixed = string_size(addr) + 8;
    let mut out = Vec::new();
    let mut chunk: Vec<OscType> = Vec::new();
    let mut chunk_data = 0;
    let mut offset = 0;
    let size_with = |n: usize, data: usize| fixed + tags_size(2 + n) + data;
    for item in items {
        let s = arg_size(&item);
        if size_with(1, s) > max_msg {
            return Err(TooLarge {
                addr: addr.to_string(),
                what: what(&item),
                needed: size_with(1, s) + BUNDLE_HEADER + ELEMENT_PREFIX,
                max_datagram,
            });
        }
        if size_with(chunk.len() + 1, chunk_data + s) > max_msg {
            let n = chunk.len();
            let mut args = Vec::with_capacity(n + 2);
            args.push(OscType::Int(i32::try_from(offset).unwrap_or(i32::MAX)));
            args.push(total_arg.clone());
            args.append(&mut chunk);
            out.push(OscMessage {
                addr: addr.to_string(),
                args,
            });
            offset += n;
            chunk_data = 0;
        }
        chunk_data += s;
        chunk.push(item);
    }
    if !chunk.is_empty() || out.is_empty() {
        let mut args = Vec::with_capacity(chunk.len() + 2);
        args.push(OscType::Int(i32::try_from(offset).unwrap_or(i32::MAX)));
        args.push(total_arg);
        args.append(&mut chunk);
        out.push(OscMessage {
            addr: addr.to_string(),
            args,
        });
    }
    Ok(out)
}

/// "a 1,404-byte message (first argument "abc…")", for errors.
fn describe(msg: &OscMessage) -> String {
    let first = msg.args.iter().find_map(|a| match a {
        OscType::String(s) => Some(s),
        _ => None,
    });
    match first {
        Some(s) => {
            let short: String = s.chars().take(40).collect();
            let more = if short.len() < s.len() { "…" } else { "" };
            format!(
                "a {}-byte message (name {short:?}{more}, {} bytes)",
                message_size(msg),
                s.len()
            )
        }
        None => format!("a {}-byte message", message_size(msg)),
    }
}

/// Packs `messages`, in order, into encoded bundles of at most `max_datagram` bytes each,
/// filling each bundle before starting the next. A message too large for an empty bundle
/// is an error (list messages must be [`chunked`] first).
pub fn pack(
    messages: Vec<OscMessage>,
    max_datagram: usize,
    timetag: OscTime,
) -> Result<Vec<Vec<u8>>, TooLarge> {
    let mut bundles: Vec<Vec<OscPacket>> = Vec::new();
    let mut current: Vec<OscPacket> = Vec::new();
    let mut size = BUNDLE_HEADER;
    for msg in messages {
        let s = ELEMENT_PREFIX + message_size(&msg);
        if BUNDLE_HEADER + s > max_datagram {
            return Err(TooLarge {
                what: describe(&msg),
                addr: msg.addr,
                needed: BUNDLE_HEADER + s,
                max_datagram,
            });
        }
        if size + s > max_datagram {
            bundles.push(std::mem::take(&mut current));
            size = BUNDLE_HEADER;
        }
        size += s;
        current.push(OscPacket::Message(msg));
    }
    if !current.is_empty() {
        bundles.push(current);
    }
    let mut out = Vec::with_capacity(bundles.len());
    for content in bundles {
        let packet = OscPacket::Bundle(OscBundle { timetag, content });
        // Encoding into a Vec cannot fail; an error here would be a rosc bug, reported as a
        // message that cannot be encoded rather than a panic.
        let bytes = rosc::encoder::encode(&packet).map_err(|e| TooLarge {
            addr: "#bundle".to_string(),
            what: format!("an unencodable bundle ({e})"),
            needed: 0,
            max_datagram,
        })?;
        out.push(bytes);
    }
    Ok(out)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Decodes datagrams back into their messages, checking each is a bundle.
    pub(crate) fn unpack(datagrams: &[Vec<u8>]) -> Vec<OscMessage> {
        let mut out = Vec::new();
        for d in datagrams {
            let (rest, packet) = rosc::decoder::decode_udp(d).expect("decodes");
            assert!(rest.is_empty());
            let OscPacket::Bundle(b) = packet else {
                panic!("not a bundle")
            };
            assert_eq!(b.timetag, IMMEDIATELY);
            for p in b.content {
                let OscPacket::Message(m) = p else {
                    panic!("nested bundle")
                };
                out.push(m);
            }
        }
        out
    }

    fn msg(addr: &str, args: Vec<OscType>) -> OscMessage {
        OscMessage {
            addr: addr.to_string(),
            args,
        }
    }

    #[test]
    fn sizes_match_the_encoder() {
        let cases = vec![
            msg("/a", vec![]),
            msg("/abc", vec![]),
            msg("/VMC/Ext/Blend/Apply", vec![]),
            msg("/VMC/Ext/OK", vec![OscType::Int(1)]),
            msg(
                "/VMC/Ext/Blend/Val",
                vec![OscType::String("EyeBlinkLeft".into()), OscType::Float(0.5)],
            ),
            msg(
                "/x",
                vec![
                    OscType::Long(-1),
                    OscType::Bool(true),
                    OscType::Bool(false),
                    OscType::Double(1.0),
                    OscType::String(String::new()),
                    OscType::String("abc".into()),
                    OscType::String("abcd".into()),
                    OscType::Blob(vec![1, 2, 3, 4, 5]),
                    OscType::Nil,
                ],
            ),
            msg("/w", (0..37).map(|i| OscType::Float(i as f32)).collect()),
        ];
        for m in cases {
            let enc = rosc::encoder::encode(&OscPacket::Message(m.clone())).unwrap();
            assert_eq!(message_size(&m), enc.len(), "{m:?}");
        }
    }

    #[test]
    fn chunked_lists_fit_and_keep_order() {
        for max in [128, 300, 1200] {
            for n in [0usize, 1, 5, 53, 300, 1000] {
                let items: Vec<OscType> = (0..n).map(|i| OscType::Float(i as f32)).collect();
                let msgs = chunked("/ferncap/weights", items, max_message(max), max, |_| {
                    String::new()
                })
                .unwrap();
                let mut expect = 0usize;
                for m in &msgs {
                    assert!(message_size(m) <= max_message(max));
                    assert_eq!(m.args[0], OscType::Int(expect as i32));
                    assert_eq!(m.args[1], OscType::Int(n as i32));
                    for a in &m.args[2..] {
                        assert_eq!(*a, OscType::Float(expect as f32));
                        expect += 1;
                    }
                }
                assert_eq!(expect, n);
                assert!(!msgs.is_empty());
                if n == 0 {
                    assert_eq!(msgs.len(), 1);
                }
                // Greedy: every chunk but the last is full (one more float, 4 data bytes
                // and at most 4 more type-tag bytes, would not fit).
                for m in &msgs[..msgs.len() - 1] {
                    assert!(message_size(m) + 8 > max_message(max));
                }
            }
        }
    }

    #[test]
    fn chunked_rejects_an_item_that_cannot_fit() {
        let long = "x".repeat(2000);
        let err = chunked(
            "/ferncap/names",
            vec![OscType::String(long)],
            max_message(1200),
            1200,
            |_| "blendshape name".to_string(),
        )
        .unwrap_err();
        assert!(err.needed > 1200);
        assert!(err.to_string().contains("blendshape name"));
    }

    #[test]
    fn pack_splits_into_bounded_bundles_in_order() {
        // 53 blendshape messages of ~30 bytes and a few more: two bundles at 1,200 bytes.
        let mut msgs = Vec::new();
        for i in 0..53 {
            msgs.push(msg(
                "/VMC/Ext/Blend/Val",
                vec![
                    OscType::String(format!("Shape{i:02}Left")),
                    OscType::Float(i as f32 / 53.0),
                ],
            ));
        }
        msgs.push(msg("/VMC/Ext/Blend/Apply", vec![]));
        msgs.push(msg("/VMC/Ext/OK", vec![OscType::Int(1)]));
        for max in [128, 400, 1200, 9000] {
            let datagrams = pack(msgs.clone(), max, IMMEDIATELY).unwrap();
            for d in &datagrams {
                assert!(d.len() <= max, "{} > {max}", d.len());
            }
            let total: usize = msgs.iter().map(|m| 4 + message_size(m)).sum();
            let min_bundles = total.div_ceil(max - BUNDLE_HEADER);
            assert!(datagrams.len() >= min_bundles);
            if max == 1200 {
                assert!(datagrams.len() >= 2, "53 × ~48 bytes do not fit one bundle");
            }
            if max == 9000 {
                assert_eq!(datagrams.len(), 1);
            }
            assert_eq!(unpack(&datagrams), msgs);
        }
    }

    #[test]
    fn pack_rejects_an_oversized_message() {
        let m = msg("/w", (0..400).map(|i| OscType::Float(i as f32)).collect());
        let err = pack(vec![m], 1200, IMMEDIATELY).unwrap_err();
        assert_eq!(err.addr, "/w");
        assert!(err.needed > 1200);
        let named = msg(
            "/VMC/Ext/Blend/Val",
            vec![OscType::String("n".repeat(1300)), OscType::Float(0.0)],
        );
        let err = pack(vec![named], 1200, IMMEDIATELY).unwrap_err();
        assert!(err.to_string().contains("1300 bytes"), "{err}");
        assert!(err.to_string().contains("/VMC/Ext/Blend/Val"), "{err}");
        assert!(pack(vec![], 1200, IMMEDIATELY).unwrap().is_empty());
    }
}
