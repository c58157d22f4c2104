//! Blendshape mapping files: rename, scale, offset, clamp or drop blendshapes on their way to
//! an animation tool. oscsink's `mapping` (protocol `vmc`) and `ferncap export --mapping`
//! (the ARKit names of a Live Link Face CSV) read the same file with the same rules.
//!
//! A JSON object whose keys are rig blendshape names, exactly as in the state stream, plus
//! `*`, the default for every blendshape:
//!
//! ```json
//! {
//!   "jawOpen":   {"name": "MouthOpen", "scale": 1.2, "clamp": [0, 1]},
//!   "tongueOut": {"drop": true},
//!   "*":         {"clamp": [0, 1]}
//! }
//! ```
//!
//! Each entry is an object with these optional fields:
//!
//! | field | type | meaning |
//! |---|---|---|
//! | `name` | non-empty string | the name sent (default: the PerfectSync name, `jawOpen` → `JawOpen`); not allowed in `*` |
//! | `scale` | number | value = weight × scale + offset (default 1) |
//! | `offset` | number | (default 0) |
//! | `clamp` | `[min, max]`, min ≤ max | the value is then clamped to [min, max] (default: none) |
//! | `drop` | boolean | `true`: never send this blendshape; `drop: true` takes no other field |
//!
//! A named entry takes the `scale`, `offset` and `clamp` it lacks from `*`. The `drop` of `*`
//! applies only to blendshapes without an entry of their own, so `"*": {"drop": true}` sends
//! only the listed ones. Any other field, a wrong type, a non-finite or out-of-range number,
//! an empty or repeated key is an error naming the key. Keys that are not in the rig are not
//! errors (one file can serve several rigs); oscsink logs them at the first frame.
//!
//! Without an entry's `name`, a blendshape goes by its PerfectSync name
//! ([`perfect_sync_name`]), which for ARKit-style rig names is Apple's ARKit name with the
//! first letter uppercased, as VMC receivers and Live Link Face both spell them.

use serde::Deserialize;
use serde_json::Value;

/// The VRM PerfectSync name of an ARKit-style blendshape name: first letter uppercased,
/// a final `_L` → `Left`, a final `_R` → `Right` (`eyeBlink_L` → `EyeBlinkLeft`,
/// `browInnerUp_R` → `BrowInnerUpRight`, `jawOpen` → `JawOpen`). Names already in that form
/// are unchanged.
pub fn perfect_sync_name(name: &str) -> String {
    let (stem, side) = if let Some(s) = name.strip_suffix("_L") {
        (s, "Left")
    } else if let Some(s) = name.strip_suffix("_R") {
        (s, "Right")
    } else {
        (name, "")
    };
    let mut out = String::with_capacity(stem.len() + side.len() + 1);
    let mut chars = stem.chars();
    if let Some(first) = chars.next() {
        out.extend(first.to_uppercase());
        out.push_str(chars.as_str());
    }
    out.push_str(side);
    out
}

/// The key of the default entry.
pub const DEFAULT_KEY: &str = "*";

#[derive(Clone, Debug, Default, PartialEq)]
struct Entry {
    name: Option<String>,
    scale: Option<f32>,
    offset: Option<f32>,
    clamp: Option<(f32, f32)>,
    drop: bool,
}

/// A parsed mapping file.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mapping {
    /// Named entries, in file order.
    entries: Vec<(String, Entry)>,
    default: Entry,
}

/// How one blendshape is sent.
#[derive(Clone, Debug, PartialEq)]
pub struct Rule {
    /// The name sent in `/VMC/Ext/Blend/Val`.
    pub name: String,
    pub scale: f32,
    pub offset: f32,
    pub clamp: Option<(f32, f32)>,
}

impl Rule {
    /// `weight × scale + offset`, clamped when the rule clamps.
    pub fn apply(&self, weight: f32) -> f32 {
        let v = weight * self.scale + self.offset;
        match self.clamp {
            Some((lo, hi)) => v.clamp(lo, hi),
            None => v,
        }
    }
}

/// The top-level object as (key, value) pairs in file order, keeping repeated keys.
struct Pairs(Vec<(String, Value)>);

impl<'de> Deserialize<'de> for Pairs {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = Pairs;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a JSON object mapping blendshape names to entries")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                mut a: A,
            ) -> Result<Self::Value, A::Error> {
                let mut out = Vec::new();
                while let Some((k, v)) = a.next_entry::<String, Value>()? {
                    out.push((k, v));
                }
                Ok(Pairs(out))
            }
        }
        d.deserialize_map(V)
    }
}

fn kind(v: &Value) -> String {
    match v {
        Value::Null => "null".to_string(),
        Value::Bool(b) => b.to_string(),
        Value::Number(n) => n.to_string(),
        Value::String(s) => {
            let short: String = s.chars().take(40).collect();
            if short.len() < s.len() {
                format!("{short:?}…")
            } else {
                format!("{s:?}")
            }
        }
        Value::Array(_) => "an array".to_string(),
        Value::Object(_) => "an object".to_string(),
    }
}

fn number(key: &str, field: &str, v: &Value) -> Result<f32, String> {
    let x = v
        .as_f64()
        .ok_or_else(|| format!("key {key:?}: {field:?} must be a number, got {}", kind(v)))?;
    let f = x as f32;
    if !f.is_finite() {
        return Err(format!(
            "key {key:?}: {field:?} is {x}, out of the range of a 32-bit float"
        ));
    }
    Ok(f)
}

fn parse_entry(key: &str, v: &Value) -> Result<Entry, String> {
    let Value::Object(obj) = v else {
        return Err(format!(
            "key {key:?}: expected an object such as {{\"scale\": 1.0}}, got {}",
            kind(v)
        ));
    };
    let mut e = Entry::default();
    for (field, fv) in obj {
        match field.as_str() {
            "name" => {
                let s = fv.as_str().ok_or_else(|| {
                    format!("key {key:?}: \"name\" must be a string, got {}", kind(fv))
                })?;
                if s.is_empty() {
                    return Err(format!("key {key:?}: \"name\" is empty"));
                }
                if key == DEFAULT_KEY {
                    return Err(format!(
                        "key {key:?}: \"name\" is not allowed in the default entry (it would \
                         give every blendshape the same name)"
                    ));
                }
                e.name = Some(s.to_string());
            }
            "scale" => e.scale = Some(number(key, "scale", fv)?),
            "offset" => e.offset = Some(number(key, "offset", fv)?),
            "clamp" => {
                let bad = || {
                    format!(
                        "key {key:?}: \"clamp\" must be [min, max] with two numbers, got {}",
                        kind(fv)
                    )
                };
                let arr = fv.as_array().ok_or_else(bad)?;
                if arr.len() != 2 {
                    return Err(bad());
                }
                let lo = number(key, "clamp", &arr[0])?;
                let hi = number(key, "clamp", &arr[1])?;
                if lo > hi {
                    return Err(format!(
                        "key {key:?}: \"clamp\" minimum {lo} is above its maximum {hi}"
                    ));
                }
                e.clamp = Some((lo, hi));
            }
            "drop" => {
                e.drop = fv.as_bool().ok_or_else(|| {
                    format!(
                        "key {key:?}: \"drop\" must be true or false, got {}",
                        kind(fv)
                    )
                })?;
            }
            other => {
                return Err(format!(
                    "key {key:?}: unknown field {other:?} (expected name, scale, offset, clamp \
                     or drop)"
                ));
            }
        }
    }
    if e.drop && obj.len() > 1 {
        return Err(format!(
            "key {key:?}: \"drop\": true takes no other field (the blendshape is not sent)"
        ));
    }
    Ok(e)
}

impl Mapping {
    /// Parses a mapping file's text; errors name the offending key.
    pub fn parse(text: &str) -> Result<Self, String> {
        let pairs: Pairs =
            serde_json::from_str(text).map_err(|e| format!("not a valid mapping: {e}"))?;
        let mut m = Mapping::default();
        let mut has_default = false;
        let mut seen = std::collections::HashSet::new();
        for (key, v) in pairs.0 {
            if key.is_empty() {
                return Err("empty key \"\": keys are blendshape names or \"*\"".to_string());
            }
            let entry = parse_entry(&key, &v)?;
            if key == DEFAULT_KEY {
                if has_default {
                    return Err(format!("key {key:?} appears twice"));
                }
                has_default = true;
                m.default = entry;
            } else {
                if !seen.insert(key.clone()) {
                    return Err(format!("key {key:?} appears twice"));
                }
                m.entries.push((key, entry));
            }
        }
        Ok(m)
    }

    /// How the rig blendshape `name` is sent; `None` when it is dropped.
    pub fn rule(&self, name: &str) -> Option<Rule> {
        let own = self.entries.iter().find(|(k, _)| k == name).map(|(_, e)| e);
        let d = &self.default;
        let e = match own {
            Some(e) if e.drop => return None,
            Some(e) => e,
            None if d.drop => return None,
            None => d,
        };
        Some(Rule {
            name: e.name.clone().unwrap_or_else(|| perfect_sync_name(name)),
            scale: e.scale.or(d.scale).unwrap_or(1.0),
            offset: e.offset.or(d.offset).unwrap_or(0.0),
            clamp: e.clamp.or(d.clamp),
        })
    }

    /// The named keys that are not among `names`.
    pub fn unknown_keys<'a>(&'a self, names: &[String]) -> Vec<&'a str> {
        self.entries
            .iter()
            .map(|(k, _)| k.as_str())
            .filter(|k| !names.iter().any(|n| n == k))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn example_mapping_renames_scales_clamps_and_drops() {
        let m = Mapping::parse(
            r#"{"jawOpen": {"name": "MouthOpen", "scale": 1.2, "clamp": [0, 1]},
                "tongueOut": {"drop": true},
                "eyeBlink_L": {"scale": 2, "offset": -0.5},
                "*": {"clamp": [0, 1]}}"#,
        )
        .unwrap();
        let jaw = m.rule("jawOpen").unwrap();
        assert_eq!(jaw.name, "MouthOpen");
        assert!((jaw.apply(0.5) - 0.6).abs() < 1e-6);
        assert_eq!(jaw.apply(0.9), 1.0);
        assert!(m.rule("tongueOut").is_none());
        // Inherits the default clamp.
        let blink = m.rule("eyeBlink_L").unwrap();
        assert_eq!(blink.name, "EyeBlinkLeft");
        assert_eq!(blink.clamp, Some((0.0, 1.0)));
        assert!((blink.apply(0.6) - 0.7).abs() < 1e-6);
        assert_eq!(blink.apply(0.1), 0.0);
        // Unlisted: the default.
        let smile = m.rule("mouthSmile_R").unwrap();
        assert_eq!(smile.name, "MouthSmileRight");
        assert_eq!(smile.apply(1.5), 1.0);
        assert_eq!(smile.apply(-0.2), 0.0);
        assert_eq!(smile.apply(0.3), 0.3);
        let names = vec!["jawOpen".to_string(), "mouthSmile_R".to_string()];
        assert_eq!(m.unknown_keys(&names), vec!["tongueOut", "eyeBlink_L"]);
    }

    #[test]
    fn empty_mapping_is_the_identity_with_perfect_sync_names() {
        for m in [Mapping::default(), Mapping::parse("{}").unwrap()] {
            let r = m.rule("browInnerUp_L").unwrap();
            assert_eq!(r.name, "BrowInnerUpLeft");
            assert_eq!(r.apply(1.7), 1.7);
            assert_eq!(r.apply(-0.3), -0.3);
        }
    }

    #[test]
    fn default_drop_is_a_whitelist() {
        let m = Mapping::parse(r#"{"*": {"drop": true}, "jawOpen": {}}"#).unwrap();
        assert_eq!(m.rule("jawOpen").unwrap().name, "JawOpen");
        assert!(m.rule("eyeBlink_L").is_none());
        // An own entry's clamp overrides the default's.
        let m =
            Mapping::parse(r#"{"*": {"clamp": [0, 1]}, "jawOpen": {"clamp": [-1, 2]}}"#).unwrap();
        assert_eq!(m.rule("jawOpen").unwrap().apply(1.5), 1.5);
        assert_eq!(m.rule("other").unwrap().apply(1.5), 1.0);
    }

    #[test]
    fn invalid_mappings_name_the_key() {
        let cases: &[(&str, &[&str])] = &[
            ("not json", &["not a valid mapping"]),
            ("[1, 2]", &["not a valid mapping", "JSON object"]),
            (r#"{"jawOpen": 1}"#, &["\"jawOpen\"", "expected an object"]),
            (
                r#"{"jawOpen": {"scal": 1}}"#,
                &["\"jawOpen\"", "unknown field \"scal\""],
            ),
            (
                r#"{"jawOpen": {"scale": "big"}}"#,
                &["\"jawOpen\"", "\"scale\" must be a number"],
            ),
            (
                r#"{"jawOpen": {"scale": 1e300}}"#,
                &["\"jawOpen\"", "out of the range"],
            ),
            (
                r#"{"jawOpen": {"offset": null}}"#,
                &["\"jawOpen\"", "\"offset\" must be a number"],
            ),
            (
                r#"{"jawOpen": {"name": 3}}"#,
                &["\"jawOpen\"", "\"name\" must be a string"],
            ),
            (
                r#"{"jawOpen": {"name": ""}}"#,
                &["\"jawOpen\"", "\"name\" is empty"],
            ),
            (
                r#"{"*": {"name": "X"}}"#,
                &["\"*\"", "not allowed in the default"],
            ),
            (
                r#"{"jawOpen": {"clamp": 1}}"#,
                &["\"jawOpen\"", "[min, max]"],
            ),
            (
                r#"{"jawOpen": {"clamp": [0]}}"#,
                &["\"jawOpen\"", "[min, max]"],
            ),
            (
                r#"{"jawOpen": {"clamp": [0, "1"]}}"#,
                &["\"jawOpen\"", "\"clamp\" must be a number"],
            ),
            (
                r#"{"jawOpen": {"clamp": [1, 0]}}"#,
                &["\"jawOpen\"", "minimum 1 is above"],
            ),
            (
                r#"{"jawOpen": {"drop": "yes"}}"#,
                &["\"jawOpen\"", "true or false"],
            ),
            (
                r#"{"jawOpen": {"drop": true, "scale": 2}}"#,
                &["\"jawOpen\"", "no other field"],
            ),
            (
                r#"{"jawOpen": {}, "jawOpen": {}}"#,
                &["\"jawOpen\"", "twice"],
            ),
            (r#"{"*": {}, "*": {}}"#, &["\"*\"", "twice"]),
            (r#"{"": {}}"#, &["empty key"]),
        ];
        for (text, needles) in cases {
            let err = Mapping::parse(text).expect_err(text);
            for n in *needles {
                assert!(err.contains(n), "{text}: {err:?} lacks {n:?}");
            }
        }
    }
}
