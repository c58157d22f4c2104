//! Launch-string templates: `pipelines/*.launch` files with `{name}` or `{name=default}`
//! placeholders. Lines starting with `#` are comments; lines are joined with spaces.

use std::collections::BTreeMap;

/// The templates shipped with ferncap (embedded, so an installed binary has them).
pub const TEMPLATES: &[(&str, &str)] = &[
    ("stage-stereo", include_str!("../stage-stereo.launch")),
    ("stage-mono", include_str!("../stage-mono.launch")),
    ("train", include_str!("../train.launch")),
    ("demo", include_str!("../demo.launch")),
    ("record", include_str!("../record.launch")),
    ("retrack", include_str!("../retrack.launch")),
    ("replay", include_str!("../replay.launch")),
    ("preview", include_str!("../preview.launch")),
    ("preview-png", include_str!("../preview-png.launch")),
];

/// A placeholder: its name and default, if any.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Placeholder {
    pub name: String,
    pub default: Option<String>,
}

/// The text of a template by name, or of a `.launch` file by path.
pub fn template(name: &str) -> Result<String, String> {
    if let Some((_, t)) = TEMPLATES.iter().find(|(n, _)| *n == name) {
        return Ok(t.to_string());
    }
    if name.ends_with(".launch") || name.contains('/') {
        return std::fs::read_to_string(name).map_err(|e| format!("{name}: {e}"));
    }
    let names: Vec<&str> = TEMPLATES.iter().map(|t| t.0).collect();
    Err(format!(
        "no pipeline {name:?}: the templates are {}, or give a .launch file",
        names.join(", ")
    ))
}

fn body(text: &str) -> String {
    text.lines()
        .filter(|l| !l.trim_start().starts_with('#'))
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join(" ")
}

/// The placeholders of a template, in order of first appearance.
pub fn placeholders(text: &str) -> Result<Vec<Placeholder>, String> {
    let b = body(text);
    let mut out: Vec<Placeholder> = Vec::new();
    let mut rest = b.as_str();
    while let Some(i) = rest.find('{') {
        let j = rest[i..]
            .find('}')
            .ok_or("a placeholder is not closed with }")?
            + i;
        let inner = &rest[i + 1..j];
        let (name, default) = match inner.split_once('=') {
            Some((n, d)) => (n.trim(), Some(d.trim().to_string())),
            None => (inner.trim(), None),
        };
        if name.is_empty() || !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return Err(format!("bad placeholder {{{inner}}}"));
        }
        match out.iter().find(|p| p.name == name) {
            Some(p) if p.default != default && default.is_some() && p.default.is_some() => {
                return Err(format!("placeholder {name} has two different defaults"));
            }
            Some(_) => {}
            None => out.push(Placeholder {
                name: name.to_string(),
                default,
            }),
        }
        rest = &rest[j + 1..];
    }
    Ok(out)
}

/// Fills a template. Every placeholder needs a value or a default; unknown keys are errors.
pub fn fill(text: &str, values: &BTreeMap<String, String>) -> Result<String, String> {
    let ph = placeholders(text)?;
    for k in values.keys() {
        if !ph.iter().any(|p| &p.name == k) {
            let names: Vec<&str> = ph.iter().map(|p| p.name.as_str()).collect();
            return Err(format!(
                "the pipeline has no placeholder {k:?} (it has {})",
                names.join(", ")
            ));
        }
    }
    let missing: Vec<&str> = ph
        .iter()
        .filter(|p| p.default.is_none() && !values.contains_key(&p.name))
        .map(|p| p.name.as_str())
        .collect();
    if !missing.is_empty() {
        return Err(format!(
            "give a value for {} (key=value)",
            missing.join(", ")
        ));
    }
    let b = body(text);
    let mut out = String::with_capacity(b.len());
    let mut rest = b.as_str();
    while let Some(i) = rest.find('{') {
        out.push_str(&rest[..i]);
        let j = rest[i..].find('}').map(|j| j + i).unwrap_or(rest.len() - 1);
        let inner = &rest[i + 1..j];
        let name = inner.split_once('=').map(|p| p.0).unwrap_or(inner).trim();
        let p = ph
            .iter()
            .find(|p| p.name == name)
            .ok_or("placeholder vanished")?;
        let v = values
            .get(name)
            .cloned()
            .or_else(|| p.default.clone())
            .unwrap_or_default();
        out.push_str(&quote(&v));
        rest = &rest[j + 1..];
    }
    out.push_str(rest);
    Ok(out)
}

/// Quotes a value for gst-launch syntax when it has spaces or quotes.
fn quote(v: &str) -> String {
    if v.is_empty()
        || v.chars()
            .any(|c| c.is_whitespace() || c == '"' || c == '\'' || c == '!')
    {
        format!("\"{}\"", v.replace('\\', "\\\\").replace('"', "\\\""))
    } else {
        v.to_string()
    }
}

/// Parses `key=value` arguments.
pub fn parse_values(args: &[String]) -> Result<BTreeMap<String, String>, String> {
    let mut m = BTreeMap::new();
    for a in args {
        let (k, v) = a
            .split_once('=')
            .ok_or_else(|| format!("{a:?} is not key=value"))?;
        if m.insert(k.to_string(), v.to_string()).is_some() {
            return Err(format!("{k} is given twice"));
        }
    }
    Ok(m)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_template_parses_and_names_its_placeholders() {
        for (name, text) in TEMPLATES {
            let ph = placeholders(text).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert!(!ph.is_empty(), "{name}");
            let mut v = BTreeMap::new();
            for p in &ph {
                if p.default.is_none() {
                    v.insert(p.name.clone(), "x".to_string());
                }
            }
            let s = fill(text, &v).unwrap();
            assert!(!s.contains('{') && !s.contains('#'), "{name}: {s}");
        }
    }

    #[test]
    fn fill_checks_keys_and_quotes() {
        let t = "# comment\nrigrender rig={rig=default}\n ! ferntrain location={out}";
        let mut v = BTreeMap::new();
        assert!(fill(t, &v).unwrap_err().contains("out"));
        v.insert("out".to_string(), "my model.ferns".to_string());
        assert_eq!(
            fill(t, &v).unwrap(),
            "rigrender rig=default ! ferntrain location=\"my model.ferns\""
        );
        v.insert("bogus".to_string(), "1".to_string());
        assert!(fill(t, &v).unwrap_err().contains("bogus"));
        assert!(parse_values(&["a=1".into(), "a=2".into()]).is_err());
        assert!(parse_values(&["noequals".into()]).is_err());
        assert!(template("no-such").is_err());
    }
}
